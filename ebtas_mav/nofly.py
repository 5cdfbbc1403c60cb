"""No-fly zones: polygons the UAVs must keep out of, the detours around them, GeoJSON input.

A zone is a simple polygon in the scenario's local east/north metres with a margin (``[[no_fly]]`` in the
scenario file, :class:`NoFlyZone`).  What the planner keeps out of is the *buffered* zone: the polygon grown by
its margin (shapely ``buffer`` with round joins, :data:`BUFFER_QUAD_SEGS` segments a quarter circle — its
vertices lie on the true offset curve, its chords at most ``margin (1 - cos(pi / 32))``, 0.1 m at 20 m, inside).
The polygon itself (without the margin) is what goes to the vehicle as its exclusion geofence and what a flown
track must not enter; the margin absorbs how a real flight deviates from the plan.

:class:`NoFlyMap` holds the buffered zones of a scenario (their union, holes filled: a point enclosed by zones is
unreachable and refused on reading) and answers the questions the planner asks:

* :meth:`NoFlyMap.blocked` — which straight lines a -> b touch a zone (vectorised, shapely 2);
* :meth:`NoFlyMap.path_lengths` / :meth:`NoFlyMap.detour` — the shortest path around the zones by a visibility
  graph: the nodes are the vertices of the zones grown by a further :data:`CLEARANCE_M` (mitre joins, so a
  detour never runs along a zone's boundary but 1 m outside it); an edge joins two nodes that see each other
  (the segment keeps half the clearance from every buffered zone, :meth:`NoFlyMap.blocked`); all node-to-node shortest paths are computed once (Dijkstra,
  scipy), and a query a -> b is ``min over u, v of |a u| + D(u, v) + |v b|`` over the nodes u visible from a and
  v visible from b (exact in this graph);
* :meth:`NoFlyMap.convex_parts` — each zone as convex pieces (constrained Delaunay triangles merged while the
  union stays convex, Hertel–Mehlhorn), for the leg optimiser's safe corridor
  (:mod:`ebtas_mav.trajectory.sca`): per slot and piece a half-plane through the piece's point nearest the
  slot, which keeps the whole slot (both ends) out of the piece; re-linearised at every SCA iteration;
* :meth:`NoFlyMap.inside` — which positions are inside a buffered zone (the evaluator's check).

:func:`load_no_fly_geojson` reads GeoJSON Polygon (and MultiPolygon) features in WGS84 longitude/latitude into
zones about a scenario origin, converting with :mod:`pymap3d` (the same tangent-plane convention as
``ebtas_mav.geodesy``), for ``ebtas scenario import --no-fly FILE``.

Shapely is imported only when a scenario has zones.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from .errors import ScenarioError
from .geodesy import geodetic_to_horizontal

#: Margin of a zone when the scenario does not give one [m].
DEFAULT_MARGIN_M = 20.0
#: Detour nodes and the leg optimiser's corridor stay this far outside the buffered zones [m].
CLEARANCE_M = 1.0
#: Segments per quarter circle of the round margin.
BUFFER_QUAD_SEGS = 8
#: Pairs evaluated at once in the (pairs x nodes x nodes) minimum of a path-length query.
_CHUNK_ELEMENTS = 4_000_000
#: Geometry caches of the maps unpickled in this process (worker processes), by (zones, clearance).
_SHARED: dict[tuple, dict] = {}


@dataclass(frozen=True)
class NoFlyZone:
    """One zone: ``polygon`` vertices ``(east_m, north_m)`` (not closed), the margin kept around it [m]."""

    id: str
    polygon: tuple[tuple[float, float], ...]
    margin_m: float = DEFAULT_MARGIN_M

    def shape(self):
        """The polygon itself (shapely), what the vehicle's fence excludes."""
        from shapely.geometry import Polygon

        return Polygon(self.polygon)

    def buffered(self):
        """The polygon grown by the margin (shapely): what the plan keeps out of."""
        poly = self.shape()
        return poly.buffer(self.margin_m, quad_segs=BUFFER_QUAD_SEGS) if self.margin_m > 0 else poly

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "polygon": [[float(e), float(n)] for e, n in self.polygon],
                "margin_m": float(self.margin_m)}


def polygon_problem(vertices: Sequence[Sequence[float]]) -> str | None:
    """Why ``vertices`` are not a valid simple polygon (None when they are)."""
    from shapely.geometry import LinearRing, Polygon

    pts = [tuple(map(float, v)) for v in vertices]
    if len(pts) >= 2 and pts[0] == pts[-1]:
        pts = pts[:-1]
    if len(pts) < 3:
        return f"needs at least 3 vertices, got {len(pts)}"
    if Polygon(pts).convex_hull.area <= 0:
        return "has no area (collinear or repeated vertices)"
    if not LinearRing(pts).is_simple or not Polygon(pts).is_valid:
        return "edges cross each other (not a simple polygon)"
    if Polygon(pts).area <= 0:
        return "has no area (collinear or repeated vertices)"
    return None


def open_ring(vertices: Sequence[Sequence[float]]) -> tuple[tuple[float, float], ...]:
    """The vertices without a repeated closing vertex."""
    pts = tuple((float(v[0]), float(v[1])) for v in vertices)
    return pts[:-1] if len(pts) >= 2 and pts[0] == pts[-1] else pts


class NoFlyMap:
    """The buffered zones of a scenario and the geometry questions about them (module docstring).

    Cheap to pickle (only the zones travel; the shapely geometry and the visibility graph are rebuilt lazily in a
    worker process), so legs solved in a process pool can take it along.
    """

    def __init__(self, zones: Iterable[NoFlyZone], clearance_m: float = CLEARANCE_M):
        self.zones = tuple(zones)
        self.clearance_m = float(clearance_m)
        self._cache: dict[str, Any] = {}

    def __bool__(self) -> bool:
        return bool(self.zones)

    def __len__(self) -> int:
        return len(self.zones)

    def __getstate__(self) -> dict:
        return {"zones": self.zones, "clearance_m": self.clearance_m}

    def __setstate__(self, state: dict) -> None:
        # a worker process receives the map with every leg: share the geometry built for the first one
        self.zones, self.clearance_m = state["zones"], state["clearance_m"]
        key = (self.zones, self.clearance_m)
        if key not in _SHARED:
            if len(_SHARED) >= 8:
                _SHARED.pop(next(iter(_SHARED)))
            _SHARED[key] = {}
        self._cache = _SHARED[key]

    def __eq__(self, other: object) -> bool:
        return isinstance(other, NoFlyMap) and (self.zones, self.clearance_m) == (other.zones, other.clearance_m)

    def __hash__(self) -> int:
        return hash((self.zones, self.clearance_m))

    # ------------------------------------------------------------------ geometry
    def _get(self, name: str, build):
        if name not in self._cache:
            self._cache[name] = build()
        return self._cache[name]

    @property
    def buffered(self) -> list:
        """Each zone's buffered polygon (shapely), in zone order."""
        return self._get("buffered", lambda: [z.buffered() for z in self.zones])

    @property
    def obstacles(self) -> list:
        """The union of the buffered zones as separate polygons, holes filled."""
        def build():
            import shapely
            from shapely.geometry import Polygon

            union = shapely.union_all(self.buffered)
            polys = list(getattr(union, "geoms", [union]))
            return [Polygon(p.exterior) for p in polys if not p.is_empty]
        return self._get("obstacles", build)

    @property
    def union(self):
        """All obstacles as one (prepared) shapely geometry."""
        def build():
            import shapely

            geom = shapely.union_all(self.obstacles)
            shapely.prepare(geom)
            return geom
        return self._get("union", build)

    @property
    def keep_out(self):
        """The obstacles grown by half the clearance (prepared): what a straight line must not touch."""
        def build():
            import shapely

            geom = self.union.buffer(0.5 * self.clearance_m, quad_segs=BUFFER_QUAD_SEGS)
            shapely.prepare(geom)
            return geom
        return self._get("keep_out", build)

    def zone_of(self, xy: Sequence[float]) -> str:
        """The id of the zone whose buffered polygon is nearest the point (the first that holds it)."""
        import shapely

        pt = shapely.points(float(xy[0]), float(xy[1]))
        dist = [float(shapely.distance(poly, pt)) for poly in self.buffered]
        return self.zones[int(np.argmin(dist))].id

    def too_close(self, xy: np.ndarray) -> np.ndarray:
        """True for each position (..., 2) in or within half the clearance of a buffered zone (or a hole they
        enclose): no route node may be there (every line from it would count as blocked)."""
        import shapely

        pts = np.asarray(xy, dtype=float)
        flat = pts.reshape(-1, 2)
        return shapely.intersects_xy(self.keep_out, flat[:, 0], flat[:, 1]).reshape(pts.shape[:-1])

    def inside(self, xy: np.ndarray) -> np.ndarray:
        """True for each position (..., 2) strictly inside a buffered zone (or a hole they enclose)."""
        import shapely

        pts = np.asarray(xy, dtype=float)
        flat = pts.reshape(-1, 2)
        return shapely.contains_xy(self.union, flat[:, 0], flat[:, 1]).reshape(pts.shape[:-1])

    def blocked(self, a_xy: np.ndarray, b_xy: np.ndarray) -> np.ndarray:
        """True for each straight line a -> b (arrays (..., 2)) that comes within half the clearance of a
        buffered zone (so that a path never starts grazing a zone: the corridor keeps what distance it starts
        with, up to the clearance); a point (a == b) when it is in or on a zone."""
        import shapely

        a, b = np.broadcast_arrays(np.asarray(a_xy, dtype=float), np.asarray(b_xy, dtype=float))
        shape = a.shape[:-1]
        a, b = a.reshape(-1, 2), b.reshape(-1, 2)
        out = np.zeros(len(a), dtype=bool)
        moving = np.any(a != b, axis=1)
        if moving.any():
            lines = shapely.linestrings(np.stack([a[moving], b[moving]], axis=1))
            out[moving] = shapely.intersects(lines, self.keep_out)
        if (~moving).any():
            out[~moving] = shapely.intersects_xy(self.union, a[~moving, 0], a[~moving, 1])
        return out.reshape(shape)

    # ------------------------------------------------------------------ visibility graph
    @property
    def nodes(self) -> np.ndarray:
        """Visibility-graph nodes (V, 2): the obstacles' vertices grown by the clearance (mitre joins), those not
        inside another obstacle."""
        def build():
            import shapely

            pts = []
            for obstacle in self.obstacles:
                grown = obstacle.buffer(self.clearance_m, join_style="mitre", mitre_limit=4.0)
                for poly in getattr(grown, "geoms", [grown]):
                    pts.append(np.asarray(poly.exterior.coords, dtype=float)[:-1])
            if not pts:
                return np.zeros((0, 2))
            v = np.vstack(pts)
            dist = shapely.distance(self.union, shapely.points(v))
            return v[dist >= 0.5 * self.clearance_m]
        return self._get("nodes", build)

    @property
    def graph(self) -> tuple[np.ndarray, np.ndarray]:
        """All-pairs shortest path lengths between the nodes (V, V) [m] and the predecessor matrix."""
        def build():
            from scipy.sparse.csgraph import shortest_path

            v = self.nodes
            n = len(v)
            if n == 0:
                return np.zeros((0, 0)), np.zeros((0, 0), dtype=int)
            i, j = np.triu_indices(n, k=1)
            free = ~self.blocked(v[i], v[j])
            w = np.zeros((n, n))
            lengths = np.linalg.norm(v[i] - v[j], axis=1)
            # csgraph reads 0 as "no edge": a zero-length edge (duplicate vertex) gets a tiny weight instead
            w[i[free], j[free]] = np.maximum(lengths[free], 1e-9)
            w[j[free], i[free]] = w[i[free], j[free]]
            dist, pred = shortest_path(w, method="D", directed=False, return_predecessors=True)
            return dist, pred
        return self._get("graph", build)

    def _visible(self, pts: np.ndarray) -> np.ndarray:
        """Distance from each point (P, 2) to each node it sees (P, V), inf where the view is blocked."""
        v = self.nodes
        p = np.repeat(pts, len(v), axis=0)
        q = np.tile(v, (len(pts), 1))
        d = np.linalg.norm(p - q, axis=1)
        d[self.blocked(p, q)] = np.inf
        return d.reshape(len(pts), len(v))

    def path_lengths(self, a_xy: np.ndarray, b_xy: np.ndarray) -> np.ndarray:
        """Length of the shortest path a -> b around the zones (arrays (..., 2)) [m]: the straight distance where
        the line is free, inf where no path exists."""
        a, b = np.broadcast_arrays(np.asarray(a_xy, dtype=float), np.asarray(b_xy, dtype=float))
        shape = a.shape[:-1]
        a, b = a.reshape(-1, 2), b.reshape(-1, 2)
        out = np.linalg.norm(b - a, axis=1)
        blocked = self.blocked(a, b)
        if blocked.any():
            out[blocked] = self._around(a[blocked], b[blocked])[0]
        return out.reshape(shape)

    def _around(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For blocked pairs (P, 2): (length, first node u, last node v) of the best path through the graph."""
        dist, _ = self.graph
        nv = len(self.nodes)
        if nv == 0:
            inf = np.full(len(a), np.inf)
            return inf, np.zeros(len(a), int), np.zeros(len(a), int)
        ends, inverse = np.unique(np.vstack([a, b]), axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        vis = self._visible(ends)
        la, lb = vis[inverse[:len(a)]], vis[inverse[len(a):]]
        length = np.empty(len(a))
        first = np.empty(len(a), dtype=int)
        last = np.empty(len(a), dtype=int)
        step = max(1, _CHUNK_ELEMENTS // max(1, nv * nv))
        for lo in range(0, len(a), step):
            sl = slice(lo, lo + step)
            through = la[sl, :, None] + dist[None, :, :]             # (p, u, v): a -> u -> ... -> v
            best_u = np.argmin(through, axis=1)                       # (p, v)
            via = np.take_along_axis(through, best_u[:, None, :], axis=1)[:, 0, :] + lb[sl]
            best_v = np.argmin(via, axis=1)
            length[sl] = via[np.arange(len(best_v)), best_v]
            last[sl] = best_v
            first[sl] = best_u[np.arange(len(best_v)), best_v]
        return length, first, last

    def detour(self, a_xy: Sequence[float], b_xy: Sequence[float]) -> np.ndarray:
        """The shortest path a -> b around the zones as a polyline (k, 2), ends exact; ``[a, b]`` if the line
        is free.  Raises :class:`ScenarioError` when no path exists (an end enclosed by zones)."""
        a = np.asarray(a_xy, dtype=float).reshape(2)
        b = np.asarray(b_xy, dtype=float).reshape(2)
        key = (tuple(a), tuple(b))
        cache = self._get("detours", dict)
        if key in cache:
            return cache[key].copy()
        if not self.blocked(a, b):
            path = np.array([a, b])
        else:
            length, first, last = self._around(a[None], b[None])
            if not np.isfinite(length[0]):
                raise ScenarioError(f"no path from {a.tolist()} to {b.tolist()} around the no-fly zones")
            _, pred = self.graph
            chain = [int(last[0])]
            while chain[-1] != int(first[0]):
                chain.append(int(pred[int(first[0]), chain[-1]]))
            chain.reverse()
            path = np.vstack([a, self.nodes[chain], b])
        cache[key] = path
        return path.copy()

    # ------------------------------------------------------------------ convex pieces
    def convex_parts(self) -> list[np.ndarray]:
        """Every obstacle as convex pieces, each a (k, 2) vertex array (counter-clockwise, not closed)."""
        def build():
            out = []
            for obstacle in self.obstacles:
                for piece in _convex_pieces(obstacle):
                    from shapely.geometry.polygon import orient

                    out.append(np.asarray(orient(piece).exterior.coords, dtype=float)[:-1])
            return out
        return self._get("parts", build)

    def part_geometries(self) -> list:
        def build():
            from shapely.geometry import Polygon

            return [Polygon(p) for p in self.convex_parts()]
        return self._get("part_geoms", build)

    def separating_halfplanes(self, q: np.ndarray, clearance_m: float | None = None
                              ) -> tuple[np.ndarray, np.ndarray]:
        """For the path ``q`` (n+1, 2) and every convex piece p: per slot k a half-plane ``a[k, p] . x >= b[k, p]``
        holding both ends of slot k and excluding the piece (its boundary line through the piece's point nearest
        the slot, moved out by ``min(clearance, distance)`` so the current slot satisfies it).  Shapes (n, P, 2)
        and (n, P).  A slot that touches a piece (distance 0) gets the outward normal of the piece's edge nearest
        the slot's midpoint, with offset 0."""
        import shapely

        clear = self.clearance_m if clearance_m is None else float(clearance_m)
        q = np.asarray(q, dtype=float)
        n = len(q) - 1
        parts = self.part_geometries()
        a = np.zeros((n, len(parts), 2))
        b = np.zeros((n, len(parts)))
        seg = np.stack([q[:-1], q[1:]], axis=1)
        degenerate = np.all(seg[:, 0] == seg[:, 1], axis=1)
        seg = seg.copy()
        seg[degenerate, 1] += 1e-9          # a zero-length slot still makes a (point-like) line
        lines = shapely.linestrings(seg)
        for p, part in enumerate(parts):
            near = shapely.shortest_line(lines, part)
            coords = shapely.get_coordinates(near).reshape(n, 2, 2)
            p_s, p_c = coords[:, 0], coords[:, 1]
            diff = p_s - p_c
            dist = np.linalg.norm(diff, axis=1)
            normal = np.zeros((n, 2))
            ok = dist > 1e-9
            normal[ok] = diff[ok] / dist[ok, None]
            if (~ok).any():
                normal[~ok] = _edge_normals(self.convex_parts()[p], 0.5 * (q[:-1] + q[1:])[~ok])
            a[:, p] = normal
            b[:, p] = np.einsum("ij,ij->i", normal, p_c) + np.minimum(clear, dist)
        return a, b


def _edge_normals(vertices: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Outward unit normal of the edge of the convex CCW polygon ``vertices`` nearest each point."""
    v0, v1 = vertices, np.roll(vertices, -1, axis=0)
    e = v1 - v0
    normals = np.column_stack([e[:, 1], -e[:, 0]]) / np.maximum(np.linalg.norm(e, axis=1), 1e-12)[:, None]
    out = np.zeros((len(points), 2))
    for k, pt in enumerate(points):
        t = np.clip(np.einsum("ij,ij->i", pt - v0, e) / np.maximum(np.einsum("ij,ij->i", e, e), 1e-12), 0, 1)
        d = np.linalg.norm(v0 + t[:, None] * e - pt, axis=1)
        out[k] = normals[int(np.argmin(d))]
    return out


def _is_convex(poly, rel_tol: float = 1e-9) -> bool:
    return poly.convex_hull.area - poly.area <= rel_tol * max(poly.area, 1.0)


def _convex_pieces(poly) -> list:
    """A polygon as convex pieces: itself when convex, else constrained Delaunay triangles merged greedily
    across shared edges while the union stays convex (Hertel–Mehlhorn)."""
    import shapely

    if _is_convex(poly):
        return [poly]
    pieces = list(shapely.constrained_delaunay_triangles(poly).geoms)
    merged = True
    while merged:
        merged = False
        for i in range(len(pieces)):
            for j in range(i + 1, len(pieces)):
                shared = pieces[i].intersection(pieces[j])
                if shared.length <= 0:
                    continue
                union = shapely.union(pieces[i], pieces[j])
                if union.geom_type == "Polygon" and _is_convex(union):
                    pieces[i] = union.simplify(0)
                    del pieces[j]
                    merged = True
                    break
            if merged:
                break
    return pieces


def no_fly_map(zones: Sequence[NoFlyZone] | NoFlyMap | None) -> NoFlyMap | None:
    """A :class:`NoFlyMap` of ``zones`` (None or empty: None)."""
    if zones is None:
        return None
    if isinstance(zones, NoFlyMap):
        return zones if zones else None
    return NoFlyMap(zones) if len(zones) else None


# ---------------------------------------------------------------------- GeoJSON
def load_no_fly_geojson(path: str | Path, origin, margin_m: float = DEFAULT_MARGIN_M,
                        id_property: str = "id") -> list[NoFlyZone]:
    """No-fly zones from a GeoJSON file: every Polygon (or each polygon of a MultiPolygon) of a
    FeatureCollection, a Feature or a bare geometry, converted from WGS84 ``[lon, lat]`` to east/north metres
    about ``origin`` (anything with ``lat``, ``lon``, ``alt_m``, e.g. :class:`~ebtas_mav.scenario.Origin`).

    A zone's id is the feature's ``id_property`` (else its ``id`` member, else ``nofly<k>``); a ``margin_m``
    property overrides ``margin_m``.  Only the outer ring is used (a hole would be a place to fly into that is
    surrounded by the zone; it is filled).  Raises :class:`ScenarioError` naming the file and the feature.
    """
    source = str(path)
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError(f"{source}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{source}: cannot read: {exc}") from None
    except json.JSONDecodeError as exc:
        raise ScenarioError(f"{source}: line {exc.lineno}: invalid JSON: {exc.msg}") from None
    if not isinstance(data, Mapping):
        raise ScenarioError(f"{source}: expected a GeoJSON object, got {type(data).__name__}")
    kind = data.get("type")
    if kind == "FeatureCollection":
        features = data.get("features")
        if not isinstance(features, list):
            raise ScenarioError(f"{source}: features: expected an array, got {features!r}")
    elif kind == "Feature":
        features = [data]
    elif kind in ("Polygon", "MultiPolygon"):
        features = [{"type": "Feature", "geometry": data, "properties": {}}]
    else:
        raise ScenarioError(f"{source}: type: expected FeatureCollection, Feature, Polygon or MultiPolygon, "
                            f"got {kind!r}")
    zones: list[NoFlyZone] = []
    for k, feat in enumerate(features):
        where = f"{source}: features[{k}]"
        if not isinstance(feat, Mapping):
            raise ScenarioError(f"{where}: expected a Feature object, got {feat!r}")
        geom = feat.get("geometry")
        props = feat.get("properties") or {}
        if not isinstance(geom, Mapping) or geom.get("type") not in ("Polygon", "MultiPolygon"):
            got = geom.get("type") if isinstance(geom, Mapping) else geom
            raise ScenarioError(f"{where}.geometry: expected a Polygon or MultiPolygon, got {got!r}")
        ident = props.get(id_property, feat.get("id", f"nofly{k + 1}")) if isinstance(props, Mapping) else None
        ident = str(ident) if ident not in (None, "") else f"nofly{k + 1}"
        margin = props.get("margin_m", margin_m) if isinstance(props, Mapping) else margin_m
        if isinstance(margin, bool) or not isinstance(margin, (int, float)) or not math.isfinite(margin) \
                or margin < 0:
            raise ScenarioError(f"{where}.properties.margin_m: expected a number >= 0, got {margin!r}")
        polys = [geom.get("coordinates")] if geom["type"] == "Polygon" else geom.get("coordinates")
        if not isinstance(polys, list) or not polys:
            raise ScenarioError(f"{where}.geometry.coordinates: expected polygon rings, got {polys!r}")
        for m, rings in enumerate(polys):
            w = f"{where}.geometry.coordinates" + (f"[{m}]" if geom["type"] == "MultiPolygon" else "")
            if not isinstance(rings, list) or not rings or not isinstance(rings[0], list):
                raise ScenarioError(f"{w}: expected a list of rings, got {rings!r}")
            ring = rings[0]
            lonlat = []
            for j, pos in enumerate(ring):
                if not (isinstance(pos, list) and len(pos) >= 2 and all(
                        isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)
                        for c in pos[:2])):
                    raise ScenarioError(f"{w}[0][{j}]: expected [lon, lat], got {pos!r}")
                if not (-180 <= pos[0] <= 180 and -90 <= pos[1] <= 90):
                    raise ScenarioError(f"{w}[0][{j}]: [lon, lat] out of range: {pos!r}")
                lonlat.append((float(pos[0]), float(pos[1])))
            arr = np.array(lonlat, dtype=float).reshape(-1, 2)
            en = geodetic_to_horizontal(arr[:, 1], arr[:, 0], origin) if len(arr) else np.zeros((0, 2))
            verts = open_ring([tuple(v) for v in en.tolist()])
            problem = polygon_problem(verts)
            if problem:
                raise ScenarioError(f"{w}: zone {ident!r} {problem}")
            zid = ident if geom["type"] == "Polygon" else f"{ident}-{m + 1}"
            zones.append(NoFlyZone(zid, verts, float(margin)))
    ids = [z.id for z in zones]
    dup = next((i for i in ids if ids.count(i) > 1), None)
    if dup is not None:
        raise ScenarioError(f"{source}: duplicate zone id {dup!r}")
    return zones


# ---------------------------------------------------------------------- random zones (tests, benchmarks)
def random_zones(scenario, count: int, seed: int, size_m: tuple[float, float] = (150.0, 400.0),
                 margin_m: float = DEFAULT_MARGIN_M, tries: int = 500,
                 across: Sequence[tuple[Sequence[float], Sequence[float]]] | None = None) -> tuple[NoFlyZone, ...]:
    """``count`` random convex zones (the convex hull of 5-8 random points in a box of a random side in
    ``size_m``) inside the scenario's map, each keeping every cruise point, start and end outside its margin and
    not overlapping another zone's margin, and each crossing at least one straight line between two of those
    nodes (so that it matters).  With ``across`` (segments ``(a, b)``, e.g. the legs of a plan without zones),
    each zone is centred near a random point of a random one of them, so that it blocks flights that would be
    flown.  Deterministic in ``seed``; raises :class:`ScenarioError` if ``tries`` draws do not place them."""
    from shapely.geometry import LineString, MultiPoint

    rng = np.random.default_rng([seed, 18])
    nodes = np.vstack([scenario.point_xy] + [np.array([u.start, u.end], float) for u in scenario.uavs])
    lo, hi = nodes.min(axis=0), nodes.max(axis=0)
    pairs = [LineString([nodes[i], nodes[j]]) for i in range(len(nodes)) for j in range(i + 1, len(nodes))]
    zones: list[NoFlyZone] = []
    taken = []
    for _ in range(tries):
        if len(zones) == count:
            break
        side = rng.uniform(*size_m)
        if across:
            a, b = (np.asarray(v, float) for v in across[int(rng.integers(len(across)))])
            centre = a + rng.uniform(0.3, 0.7) * (b - a) + rng.uniform(-0.2, 0.2, 2) * side
        else:
            centre = rng.uniform(lo, hi)
        pts = centre + rng.uniform(-side / 2, side / 2, size=(int(rng.integers(5, 9)), 2))
        hull = MultiPoint([tuple(p) for p in pts]).convex_hull
        if hull.geom_type != "Polygon" or hull.area < 0.2 * side * side:
            continue
        grown = hull.buffer(margin_m + 2 * CLEARANCE_M)
        if any(grown.contains(type(hull.centroid)(*p)) or grown.distance(type(hull.centroid)(*p)) < 1.0
               for p in nodes):
            continue
        if any(grown.intersects(t) for t in taken):
            continue
        if not any(line.intersects(hull) for line in pairs):
            continue
        verts = tuple((round(float(x), 1), round(float(y), 1)) for x, y in list(hull.exterior.coords)[:-1])
        if polygon_problem(verts):
            continue
        zones.append(NoFlyZone(f"z{len(zones) + 1}", verts, float(margin_m)))
        taken.append(grown.buffer(margin_m))
    if len(zones) < count:
        raise ScenarioError(f"could not place {count} no-fly zones in {tries} draws (placed {len(zones)})")
    return tuple(zones)
