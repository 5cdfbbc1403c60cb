"""How long the ground station waits for a vehicle, and how it resends meanwhile: one policy for every exchange of
both clients (mission and fence upload and download, parameters, commands).

A request that is not answered in time is resent: after :attr:`Patience.first_s` for the message that opens an
exchange (QGroundControl waits 1.5 s for the autopilot's first answer), after :attr:`Patience.next_s` between the
items of a transfer under way (the mission protocol's 250 ms), each further wait doubling up to
:attr:`Patience.max_wait_s`.  The exchange is given up only when the vehicle has left it unanswered for
:attr:`Patience.give_up_s` wall seconds *and* at least :attr:`Patience.min_resends` resends went out: a vehicle
that is silent for 5 s — a simulator the machine did not schedule for a while, a link that drops out for a
moment — is waited for, and a vehicle that really is gone is reported after 8 s.  Any answer that belongs to the
exchange restarts the count.

:class:`Silence` follows one exchange: ``wait_s`` is how long to wait now; after a wait without an answer,
:meth:`Silence.expired` says whether to give up (else the caller resends and waits the doubled time); after an
answer, :meth:`Silence.answered` restarts it.
"""
from __future__ import annotations

import time
from dataclasses import dataclass


@dataclass(frozen=True)
class Patience:
    """The ground station's waiting policy (see the module docstring); all times in wall seconds."""

    first_s: float = 1.5      #: wait for the answer to the message that opens an exchange
    next_s: float = 0.25      #: wait for the next request of a transfer under way
    max_wait_s: float = 1.5   #: longest single wait between two resends
    give_up_s: float = 8.0    #: silence after which the exchange fails ...
    min_resends: int = 5      #: ... once at least this many resends went out

    def __post_init__(self) -> None:
        for name in ("first_s", "next_s", "max_wait_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"Patience.{name}: must be > 0 s, got {getattr(self, name)!r}")
        if not self.give_up_s >= 0:
            raise ValueError(f"Patience.give_up_s: must be >= 0 s, got {self.give_up_s!r}")
        if not self.min_resends >= 0:
            raise ValueError(f"Patience.min_resends: must be >= 0, got {self.min_resends!r}")

    def silence(self, first: bool = True) -> "Silence":
        """A :class:`Silence` that starts now, waiting :attr:`first_s` (``first``) or :attr:`next_s`."""
        return Silence(self, self.first_s if first else self.next_s)


#: The default policy of both clients.
PATIENCE = Patience()


class Silence:
    """The waits of one exchange under a :class:`Patience`."""

    def __init__(self, patience: Patience, wait_s: float):
        self.patience = patience
        self.wait_s = float(wait_s)   #: how long to wait for the answer now
        self.since = time.monotonic()  #: when the vehicle last answered (or the exchange began)
        self.resends = 0              #: resends since then

    @property
    def silent_s(self) -> float:
        """Wall seconds since the vehicle last answered this exchange."""
        return time.monotonic() - self.since

    def answered(self, next_wait_s: float | None = None) -> None:
        """An answer came: the silence restarts, the next wait is ``next_wait_s`` (default: :attr:`Patience.next_s`)."""
        self.since = time.monotonic()
        self.resends = 0
        self.wait_s = self.patience.next_s if next_wait_s is None else float(next_wait_s)

    def expired(self) -> bool:
        """A wait passed without an answer: True when the exchange is to be given up; otherwise count the resend
        the caller makes now and double the next wait (up to :attr:`Patience.max_wait_s`)."""
        p = self.patience
        if self.resends >= p.min_resends and self.silent_s >= p.give_up_s:
            return True
        self.resends += 1
        self.wait_s = min(2.0 * self.wait_s, max(p.max_wait_s, self.wait_s))
        return False
