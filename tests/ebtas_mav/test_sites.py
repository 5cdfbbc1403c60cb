"""Real sites: ebtas scenario import from GeoJSON / CSV / KML points and OpenCelliD / GeoJSON cell sites.

Positions are checked against pymap3d called here directly (not through ebtas_mav.sites), both ways: the imported
east/north against ``geodetic2enu`` of the file's latitude/longitude, and the latitude/longitude an exported
mission would fly (``enu2geodetic`` at ``up = 0``, as mission_export.geodesy does) against the file's.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pymap3d
import pytest

from ebtas_mav.cli import main
from ebtas_mav.scenario import load_scenario
from ebtas_mav.sites import SiteError, read_cell_sites, read_points

ROOT = Path(__file__).resolve().parents[2]
SITE = ROOT / "examples" / "site"
ORIGIN = (47.3977, 8.5456, 488.0)
WGS84 = pymap3d.Ellipsoid.from_name("wgs84")

#: east/north [m] of the test points about ORIGIN: up to 3 km out, so earth curvature matters (0.7 m drop at 3 km)
ENU = [(150.0, 120.0), (-2100.0, 900.0), (2950.0, -400.0), (30.0, -2990.0), (1234.5, 2345.6), (-800.0, -1700.0)]
Q = [120.0, 85.5, 240.0, 0.0, 300.0, 60.0]


def _geodetic(e, n):
    lat, lon, _ = pymap3d.enu2geodetic(e, n, 0.0, *ORIGIN, ell=WGS84)
    return float(lat), float(lon)


LATLON = [_geodetic(e, n) for e, n in ENU]


def _metres(lat1, lon1, lat2, lon2):
    """Horizontal distance between two geodetic points [m] (pymap3d ENU about the first)."""
    e, n, _ = pymap3d.geodetic2enu(lat2, lon2, ORIGIN[2], lat1, lon1, ORIGIN[2], ell=WGS84)
    return math.hypot(e, n)


def write_geojson(path, latlon=LATLON, q=Q, prop="q_mbit"):
    feats = [{"type": "Feature", "id": f"P{i + 1}", "geometry": {"type": "Point", "coordinates": [lon, lat, 431.0]},
              "properties": {"name": f"Pylon {i + 1}", prop: qq}} for i, ((lat, lon), qq) in enumerate(zip(latlon, q))]
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}, indent=1))
    return path


def write_csv(path, latlon=LATLON, q=Q):
    rows = ["name,latitude,longitude,q_mbit,hover_s"]
    rows += [f"P{i + 1},{lat!r},{lon!r},{qq},{2 if i == 0 else ''}" for i, ((lat, lon), qq) in enumerate(zip(latlon, q))]
    path.write_text("\n".join(rows) + "\n")
    return path


def write_kml(path, latlon=LATLON, q=Q):
    marks = "".join(
        f"""    <Placemark>
      <name>P{i + 1}</name>
      <ExtendedData><Data name="q_mbit"><value>{qq}</value></Data></ExtendedData>
      <Point><coordinates>{lon!r},{lat!r},0</coordinates></Point>
    </Placemark>
""" for i, ((lat, lon), qq) in enumerate(zip(latlon, q)))
    path.write_text(f"""<?xml version="1.0" encoding="UTF-8"?>
<kml xmlns="http://www.opengis.net/kml/2.2">
  <Document>
    <name>pylons</name>
{marks}  </Document>
</kml>
""")
    return path


def write_cells(path, header=True):
    rows = ["radio,mcc,net,area,cell,unit,lon,lat,range,samples,changeable,created,updated,averageSignal"] if header \
        else []
    for k, (radio, e, n) in enumerate([("LTE", 0.0, 500.0), ("LTE", 3.0, 504.0), ("GSM", 1000.0, 0.0),
                                       ("NR", 2500.0, -500.0), ("LTE", 9000.0, 9000.0)]):
        lat, lon = _geodetic(e, n)
        rows.append(f"{radio},228,1,1301,{2654310 + k},0,{lon!r},{lat!r},1500,10,1,1459770000,1700000000,0")
    path.write_text("\n".join(rows) + "\n")
    return path


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def import_args(points, gbs, out, *extra):
    return ("scenario", "import", "--points", points, "--gbs", gbs, "--uavs", 2, "--start",
            f"{ORIGIN[0]},{ORIGIN[1]}", "-o", out, *extra)


# ------------------------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("writer,suffix", [(write_geojson, ".geojson"), (write_csv, ".csv"), (write_kml, ".kml")])
def test_import_round_trips_positions_within_a_tenth_of_a_millimetre(tmp_path, capsys, writer, suffix):
    points = writer(tmp_path / f"points{suffix}")
    cells = write_cells(tmp_path / "cells.csv")
    out = tmp_path / "s.toml"
    code, stdout, err = run(capsys, *import_args(points, cells, out))
    assert code == 0, err
    sc = load_scenario(out)
    assert (sc.origin.lat, sc.origin.lon, sc.origin.alt_m) == ORIGIN
    assert [p.id for p in sc.cruise_points] == [f"P{i + 1}" for i in range(len(ENU))]
    assert [p.q_mbit for p in sc.cruise_points] == Q
    worst_enu = worst_geo = 0.0
    for p, (lat, lon), (e_true, n_true) in zip(sc.cruise_points, LATLON, ENU):
        assert (p.lat, p.lon) == (lat, lon)                           # the geodetic positions are kept as read
        # independently: pymap3d's ENU of the file's lat/lon at the point's own ground (tangent-plane) height
        e, n, u = pymap3d.geodetic2enu(lat, lon, ORIGIN[2], *ORIGIN, ell=WGS84)
        e, n, _ = pymap3d.geodetic2enu(lat, lon, ORIGIN[2] - u, *ORIGIN, ell=WGS84)
        worst_enu = max(worst_enu, math.hypot(p.east_m - e, p.north_m - n), math.hypot(p.east_m - e_true,
                                                                                         p.north_m - n_true))
        # what an exported mission flies over: enu2geodetic at up = 0 of the imported east/north
        lat2, lon2, _ = pymap3d.enu2geodetic(p.east_m, p.north_m, 0.0, *ORIGIN, ell=WGS84)
        worst_geo = max(worst_geo, _metres(lat, lon, lat2, lon2))
    assert worst_enu < 0.1 and worst_geo < 0.1
    assert worst_enu < 1e-4 and worst_geo < 1e-4   # in fact far better (the brief asks 0.1 m)
    # the hover column of the CSV
    if suffix == ".csv":
        assert sc.cruise_points[0].hover_s == 2.0 and sc.cruise_points[1].hover_s == 0.0
    # GBSs: LTE and NR kept, the GSM cell and the one 12.7 km away dropped, the second LTE sector merged
    assert [g.id for g in sc.gbs] == ["LTE-228-1-1301-2654310", "NR-228-1-1301-2654313"]
    for g, (e, n) in zip(sc.gbs, [(0.0, 500.0), (2500.0, -500.0)]):
        assert math.hypot(g.east_m - e, g.north_m - n) < 1e-4
        assert g.lat is not None
    assert "4 cruise points" not in stdout and "2 GBSs (of 5 cell rows: 1 of other radio types, 1 beyond 2000 m, " \
                                                "1 merged" in stdout
    u = sc.uavs[0]
    assert u.start == pytest.approx((0.0, 0.0), abs=1e-9) and u.start_geo == (ORIGIN[0], ORIGIN[1])


def test_import_options_end_origin_radio_and_distance(tmp_path, capsys):
    points = write_geojson(tmp_path / "p.geojson")
    cells = write_cells(tmp_path / "cells.csv", header=False)   # OpenCelliD's per-country files have no header
    end = LATLON[4]
    out = tmp_path / "s.json"
    code, _, err = run(capsys, *import_args(points, cells, out, "--end", f"{end[0]},{end[1]}", "--origin",
                                            f"{LATLON[0][0]},{LATLON[0][1]}", "--ground-alt-m", 431,
                                            "--gbs-radio", "all", "--gbs-max-m", 20000, "--gbs-merge-m", 0,
                                            "--name", "custom"))
    assert code == 0, err
    sc = load_scenario(out)
    assert sc.name == "custom" and sc.origin.lat == LATLON[0][0] and sc.origin.alt_m == 431.0
    assert sc.cruise_points[0].east_m == pytest.approx(0.0, abs=1e-6)
    e, n, u = pymap3d.geodetic2enu(*end, 431.0, LATLON[0][0], LATLON[0][1], 431.0, ell=WGS84)
    assert sc.uavs[1].end == pytest.approx((e, n), abs=0.01)
    assert len(sc.gbs) == 5                                        # every radio, every distance, no merging


def test_scenario_info_prints_origin_and_geodetic_positions(tmp_path, capsys):
    out = tmp_path / "s.toml"
    assert run(capsys, *import_args(write_kml(tmp_path / "p.kml"), write_cells(tmp_path / "c.csv"), out))[0] == 0
    code, stdout, _ = run(capsys, "scenario", "info", out)
    assert code == 0
    assert "origin 47.3977000, 8.5456000, ground 488.0 m AMSL" in stdout
    assert f"{LATLON[1][0]:.7f}" in stdout and f"{LATLON[1][1]:.7f}" in stdout
    code, stdout, _ = run(capsys, "scenario", "info", out, "--json")
    info = json.loads(stdout)
    assert info["origin"] == {"lat": ORIGIN[0], "lon": ORIGIN[1], "alt_m": ORIGIN[2]}
    assert info["cruise_points"][2]["lat"] == LATLON[2][0] and info["gbs"][0]["lon"] is not None
    assert info["uavs"][0]["start_geo"] == [ORIGIN[0], ORIGIN[1]]


def test_edited_east_m_disagreeing_with_lat_lon_is_refused(tmp_path, capsys):
    out = tmp_path / "s.toml"
    assert run(capsys, *import_args(write_csv(tmp_path / "p.csv"), write_cells(tmp_path / "c.csv"), out))[0] == 0
    text = out.read_text()
    sc = load_scenario(out)
    moved = text.replace(f"east_m = {sc.cruise_points[1].east_m!r}", f"east_m = {sc.cruise_points[1].east_m + 5!r}")
    assert moved != text
    out.write_text(moved)
    code, _, err = run(capsys, "scenario", "info", out)
    assert code == 2
    assert err.count("\n") == 1 and "cruise_points[1]" in err and "5.00 m from its east/north" in err


def test_example_site_imports_as_committed():
    """examples/site/site.toml is what the README's import command makes of the example data."""
    sc = load_scenario(SITE / "site.toml")
    pts = read_points(SITE / "pylons.geojson")
    assert [p.id for p in sc.cruise_points] == [p.id for p in pts]
    for p, q in zip(sc.cruise_points, pts):
        e, n, u = pymap3d.geodetic2enu(q.lat, q.lon, 488.0, 47.3977, 8.5456, 488.0, ell=WGS84)
        assert math.hypot(p.east_m - e, p.north_m - n) < 0.01 and p.q_mbit == q.q_mbit
    assert len(sc.gbs) == 4 and len(read_cell_sites(SITE / "cells.csv")) == 8
    assert [z.id for z in sc.no_fly] == ["Z1"]


# ------------------------------------------------------------------------------------------- bad input
def _bad(capsys, tmp_path, points_text=None, points_name="p.csv", cells_text=None, cells_name="c.csv", *extra):
    points = tmp_path / points_name
    if points_text is None:
        write_csv(points)
    else:
        points.write_text(points_text)
    cells = tmp_path / cells_name
    if cells_text is None:
        write_cells(cells)
    else:
        cells.write_text(cells_text)
    out = tmp_path / "s.toml"
    code, stdout, err = run(capsys, *import_args(points, cells, out, *extra))
    assert code == 2, (stdout, err)
    assert err.startswith("ebtas: error: ") and err.count("\n") == 1, err   # one line
    assert not out.exists()
    return err


GOOD_CSV = "id,lat,lon,q_mbit\nA,47.40,8.55,100\nB,47.41,8.56,200\n"


@pytest.mark.parametrize("text,expect", [
    (GOOD_CSV + "C,47.42,abc,50\n", "p.csv: line 4: longitude: expected a number, got 'abc'"),
    (GOOD_CSV + "C,97.42,8.57,50\n", "p.csv: line 4: latitude: must be within [-90, 90], got '97.42'"),
    (GOOD_CSV + "C,47.42,8.57,-5\n", "p.csv: line 4: q_mbit: must be >= 0, got '-5'"),
    (GOOD_CSV + "C,47.42,8.57\n", "p.csv: line 4: 3 fields, the header has 4"),
    (GOOD_CSV + "\n\nA,47.43,8.58,1\n", "p.csv: line 6: duplicate id 'A' (also line 2)"),
    ("id,lat,lon,volume\nA,47.4,8.55,1\n", "p.csv: line 1: no data volume [Mbit] column (looked for q_mbit; "
                                          "the header has id, lat, lon, volume); choose one with --q-property"),
    ("id,y,x,q_mbit\nA,47.4,8.55,1\n", "p.csv: line 1: no latitude column (looked for lat, latitude"),
    ("", "p.csv: empty file"),
    ("id,lat,lon,q_mbit\n", "p.csv: no points in the file"),
])
def test_bad_point_csv_rows_give_one_line_with_the_row(capsys, tmp_path, text, expect):
    assert expect in _bad(capsys, tmp_path, text)


def test_bad_geojson_features(capsys, tmp_path):
    good = {"type": "Feature", "geometry": {"type": "Point", "coordinates": [8.55, 47.4]}, "properties": {"q_mbit": 1}}
    line = dict(good, geometry={"type": "LineString", "coordinates": [[8.55, 47.4], [8.56, 47.41]]},
                properties={"name": "wire", "q_mbit": 1})
    fc = {"type": "FeatureCollection", "features": [good, dict(good, id="x"), line]}
    err = _bad(capsys, tmp_path, json.dumps(fc), "p.geojson")
    assert "p.geojson: features[2] (wire): geometry: expected a Point, got 'LineString'" in err
    fc["features"] = [good, dict(good, properties={"volume": 3})]
    err = _bad(capsys, tmp_path, json.dumps(fc), "p.geojson")
    assert "features[1]: no property 'q_mbit'" in err and "it has volume" in err and "--q-property" in err
    # with --q-property the same file reads
    points = tmp_path / "ok.geojson"
    points.write_text(json.dumps({"type": "FeatureCollection", "features": [dict(good, properties={"volume": 3})]}))
    assert [p.q_mbit for p in read_points(points, q_property="volume")] == [3.0]
    fc["features"] = [dict(good, geometry={"type": "Point", "coordinates": [8.55]})]
    assert "features[0]: coordinates: expected [lon, lat], got [8.55]" in _bad(capsys, tmp_path, json.dumps(fc),
                                                                              "p.geojson")
    assert "p.geojson: line 3: invalid JSON" in _bad(capsys, tmp_path, '{"type":\n "FeatureCollection",\n ]',
                                                     "p.geojson")
    assert "expected a GeoJSON FeatureCollection or Feature, got 'Polygon'" in _bad(
        capsys, tmp_path, json.dumps({"type": "Polygon", "coordinates": []}), "p.geojson")


def test_bad_kml_placemarks_name_their_line(capsys, tmp_path):
    good = write_kml(tmp_path / "good.kml", LATLON[:2], Q[:2]).read_text()
    no_q = good.replace('<ExtendedData><Data name="q_mbit"><value>85.5</value></Data></ExtendedData>', "")
    line = no_q.splitlines().index("      <name>P2</name>")   # 0-based index of the name: the Placemark is above
    err = _bad(capsys, tmp_path, no_q, "p.kml")
    assert f"p.kml: line {line} (placemark 'P2'): no ExtendedData 'q_mbit'" in err
    poly = good.replace("<Point><coordinates>", "<LineString><coordinates>", 1).replace(
        "</coordinates></Point>", "</coordinates></LineString>", 1)
    first = good.splitlines().index("    <Placemark>") + 1                   # its 1-based line
    assert first == 5
    assert f"p.kml: line {first} (placemark 'P1'): expected a Point placemark, got LineString" in _bad(
        capsys, tmp_path, poly, "p.kml")
    broken = good.replace("</name>", "</nam>", 2).replace("</nam>", "</name>", 1)   # P1's name tag mismatched
    assert f"p.kml: line {first + 1}: invalid XML: mismatched tag" in _bad(capsys, tmp_path, broken, "p.kml")
    bad_coord = good.replace(f"{LATLON[0][1]!r},{LATLON[0][0]!r},0", "8.5,north,0")
    assert f"p.kml: line {first} (placemark 'P1'): latitude: expected a number, got 'north'" in _bad(
        capsys, tmp_path, bad_coord, "p.kml")


def test_bad_cell_site_rows(capsys, tmp_path):
    header = "radio,mcc,net,area,cell,unit,lon,lat,range,samples,changeable,created,updated,averageSignal\n"
    row = "LTE,228,1,1301,26543105,0,8.548912,47.401747,1200,87,1,1459770000,1700000000,0\n"
    assert "c.csv: line 3: radio: expected one of GSM, UMTS, CDMA, LTE, NR, got 'WIFI'" in _bad(
        capsys, tmp_path, None, "p.csv", header + row + row.replace("LTE", "WIFI"))
    assert "c.csv: line 2: 13 fields, expected 14 (OpenCelliD's radio,mcc,net" in _bad(
        capsys, tmp_path, None, "p.csv", row + row.rsplit(",", 1)[0] + "\n")
    assert "c.csv: line 2: cell: expected a whole number, got '1.5'" in _bad(
        capsys, tmp_path, None, "p.csv", header + row.replace("26543105", "1.5"))
    assert "c.csv: line 3: duplicate id 'LTE-228-1-1301-26543105' (also line 2)" in _bad(
        capsys, tmp_path, None, "p.csv", header + row + row)
    assert "c.csv: no cell site of radio type LTE, NR (1 sites, radio types GSM; choose with --gbs-radio)" in _bad(
        capsys, tmp_path, None, "p.csv", header + row.replace("LTE", "GSM"))
    far = row.replace("8.548912,47.401747", "9.548912,47.401747")
    assert "none of the 1 cell sites of the chosen radio types is within 2000 m of a cruise point" in _bad(
        capsys, tmp_path, None, "p.csv", header + far)
    assert "c.txt: unknown cell-site file format '.txt'" in _bad(capsys, tmp_path, None, "p.csv", row, "c.txt")


def test_bad_command_line_values(capsys, tmp_path):
    points, cells = write_csv(tmp_path / "p.csv"), write_cells(tmp_path / "c.csv")
    for extra, expect in ((("--end", "47.4"), "--end: expected LAT,LON in degrees, got '47.4'"),
                          (("--origin", "47.4,181"), "--origin: longitude: must be within [-180, 180]"),
                          (("--gbs-radio", "LTE,5G"), "radio types: unknown 5G"),
                          (("--gbs-max-m", "-1"), "--gbs-max-m must be >= 0")):
        code, _, err = run(capsys, *import_args(points, cells, tmp_path / "s.toml", *extra))
        assert code == 2 and expect in err and err.count("\n") == 1, err
    code, _, err = run(capsys, "scenario", "import", "--points", points, "--gbs", cells, "--uavs", 9, "--start",
                       "47.3977,8.5456", "-o", tmp_path / "s.toml")
    assert code == 2 and "--uavs 9 is more than the 6 points" in err
    code, _, err = run(capsys, *import_args(tmp_path / "missing.csv", cells, tmp_path / "s.toml"))
    assert code == 2 and "missing.csv: no such file" in err


def test_no_fly_file_goes_into_the_scenario_or_is_refused(capsys, tmp_path):
    points, cells = write_geojson(tmp_path / "p.geojson"), write_cells(tmp_path / "c.csv")
    zone = [_geodetic(e, n) for e, n in ((400.0, -300.0), (700.0, -300.0), (700.0, -100.0), (400.0, -100.0))]
    nf = tmp_path / "zones.geojson"
    nf.write_text(json.dumps({"type": "FeatureCollection", "features": [{
        "type": "Feature", "id": "Z", "properties": {"margin_m": 10},
        "geometry": {"type": "Polygon", "coordinates": [[[lon, lat] for lat, lon in zone + zone[:1]]]}}]}))
    out = tmp_path / "s.toml"
    code, stdout, err = run(capsys, *import_args(points, cells, out, "--no-fly", nf))
    assert code == 0, err
    sc = load_scenario(out)
    assert [z.id for z in sc.no_fly] == ["Z"] and sc.no_fly[0].margin_m == 10.0
    got = np.array(sorted(map(tuple, np.round(np.array(sc.no_fly[0].polygon), 3))))
    assert np.allclose(got, sorted([(400.0, -300.0), (700.0, -300.0), (700.0, -100.0), (400.0, -100.0)]), atol=2e-3)
    assert "1 no-fly zones" in stdout


def test_readers_reject_unknown_suffixes(tmp_path):
    with pytest.raises(SiteError, match=r"p\.gpx: unknown point file format '\.gpx'"):
        read_points(tmp_path / "p.gpx")
