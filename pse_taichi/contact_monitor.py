"""The contact check of adjacent tethers after each step: the separations and along-track
gaps of each pair, the first contact (closer than the contact distance, or passed through:
a gap whose sign changed) and the least separation since the last output row.  Units m, s.
"""
from __future__ import annotations

import math

from .core import observables as obs
from .core.evaluators import ContactEvaluator
from .events import Event


class ContactStop(Exception):
    """The contact check of the last step, made in the next step's first launch, found the
    first contact and the run stops there (the next step is abandoned, the state kept)."""


class ContactMonitor:
    """The contact checks of one run, on the state of its stepper (``stepper.t``, ``q``).

    ``due``: the last step's check is still to be made (by the next step's first kernel
    launch, :meth:`in_step`, or by :meth:`flush`); ``event``: the first contact, or None;
    ``events``: the run's list, which the contact is appended to.
    """

    # what get_state keeps of the monitor, under the state keys of Simulation
    STATE = {"contact_event": "event", "_window_sep_min": "window_min", "_last_gap": "last_gap",
             "_sep_now": "sep_now", "_contact_due": "due"}

    def __init__(self, stepper, distance: float, stop: bool, events: list):
        self.stepper = stepper
        self.distance = distance          # m: closer than this is a contact
        self.stop = stop                  # whether the first contact stops the run
        self.events = events
        self.event: Event | None = None
        self.evaluator: ContactEvaluator | None = None
        self.window_min = math.inf        # least separation since the window's last reset, m
        self.sep_now: list[float] = []    # the separations (m) of the state last checked
        self.last_gap: list[float] = []   # and its along-track gaps (m)
        self.due = False

    def bind(self, mesh) -> None:
        """Check the tethers of this mesh from now on."""
        self.evaluator = ContactEvaluator(mesh.tether_offsets)

    def geometry(self) -> tuple[list[float], list[float]]:
        """Separations and along-track gaps of adjacent tethers, m (one kernel launch).

        The gaps are taken in the frame the support defines (radial = the mean main-
        satellite direction, along-track = the support direction, which lies along X_o):
        only their sign matters, and this frame needs no centre of mass.
        """
        return self.evaluator.evaluate(self.stepper.q[:, :3])

    def take_geometry(self) -> None:
        """Start the checks from the current state (no contact looked for)."""
        self.sep_now, self.last_gap = self.geometry()

    def in_step(self, sep: list[float], gaps: list[float]) -> None:
        """The check made by a step's first launch; raises ContactStop to end the run."""
        if self.apply(sep, gaps):
            raise ContactStop

    def flush(self) -> bool:
        """Make the last step's contact check now if no step made it; True: stop there.
        Where the last step started the next one, that launch has the geometry already."""
        if not self.due:
            return False
        self.due = False
        st = self.stepper
        if st.started and st.ev.n_tethers > 0:
            return self.apply(*st.ev.contact_result())
        return self.check()

    def check(self) -> bool:
        """The contact check of the current state in a launch of its own."""
        if self.stepper.mesh.n_tethers < 2:
            return False
        return self.apply(*self.geometry())

    def apply(self, s_now: list[float], g_now: list[float]) -> bool:
        """Separation after a step; contact when closer than ``distance`` or passed through.

        ``s_now``, ``g_now``: the separations and along-track gaps (m) of the tether pairs,
        as Python floats (a few pairs: NumPy calls on 1-3 values cost more).
        Returns True when the run is to stop here (the first contact, ``stop``)."""
        g_last = self.last_gap
        self.sep_now, self.last_gap = s_now, g_now
        least = min(s_now)
        if least < self.window_min:
            self.window_min = least
        if self.event is not None:
            return False
        if least >= self.distance:   # after most steps: every pair apart, no gap's sign changed
            for gap_j, gap_0 in zip(g_now, g_last):
                if not gap_j * gap_0 > 0.0:
                    break
            else:
                return False
        for j, (sep_j, gap_j, gap_0) in enumerate(zip(s_now, g_now, g_last)):
            # the sign changed (to or from zero included); False where either gap is NaN
            crossed = gap_j * gap_0 <= 0.0 and gap_j != gap_0
            if sep_j < self.distance or crossed:
                break
        else:
            return False
        st = self.stepper
        mesh, q = st.mesh, st.q
        X = q[:, :3]
        na, nb = mesh.tether_nodes(j), mesh.tether_nodes(j + 1)
        d, i, s, k, t = obs.polyline_separation(X[na], X[nb])
        pa = (1 - s) * q[na[i], 3] + s * q[na[i + 1], 3]
        pb = (1 - t) * q[nb[k], 3] + t * q[nb[k + 1], 3]
        if crossed:
            self.window_min = 0.0
        self.event = Event(st.t, "contact", {"tethers": f"{j + 1}-{j + 2}", "p_a": pa, "p_b": pb,
                                             "distance": d, "passed_through": crossed})
        self.events.append(self.event)
        return self.stop

    def window(self, reset: bool) -> tuple[list[float], float]:
        """The separations now (m) and their minimum over every step since the last
        reset (NaN with one tether), which the reset starts again."""
        sep = self.sep_now
        wmin = min(self.window_min, min(sep)) if sep else math.nan
        if reset:
            self.window_min = math.inf
        return sep, wmin

    def state(self) -> dict:
        """Deep copies of what the monitor carries from step to step (Simulation's keys)."""
        import copy
        return {key: copy.deepcopy(getattr(self, attr)) for key, attr in self.STATE.items()}

    def restore(self, s: dict) -> None:
        import copy
        for key, attr in self.STATE.items():
            setattr(self, attr, copy.deepcopy(s[key]))
        self.sep_now, self.last_gap = [float(x) for x in s["_sep_now"]], [float(x) for x in s["_last_gap"]]
