"""What a managed controller may tell the valve in each lifecycle state (ROS-free).

Why a core of its own: the Python and the C controller obey one contract
(docs/NODES.md "Lifecycle"), and the rules are timing rules a fake clock
can test: only `active` drives the valve with the law's output; every other
state sends 0 V or nothing; leaving `active` (deactivate, an error, shutdown)
sends one 0 V at once, stamped one tick past the last answer
(model.safety.failsafe_stamp_ns), and holds it; activation starts the law
from a reset state. A configured controller answers each sample it is sent,
0 V while inactive: the lockstep plant steps on answers and would stall
otherwise, and a rig's valve driver hears a fresh "valve closed" each tick
instead of a silence its own watchdog would have to judge.
Without samples an inactive controller repeats the 0 V every `hold_period`
(a valve driver that holds the newest command by stamp keeps it).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from ..model.safety import failsafe_stamp_ns

#: lifecycle_msgs/State labels of the primary states and the transition states
UNCONFIGURED, INACTIVE, ACTIVE, FINALIZED = "unconfigured", "inactive", "active", "finalized"
PRIMARY_STATES = (UNCONFIGURED, INACTIVE, ACTIVE, FINALIZED)
#: the valve commands a state allows: None (nothing: no publisher), "zero" or "law"
VALVE_IN_STATE = {UNCONFIGURED: None, INACTIVE: "zero", ACTIVE: "law", FINALIZED: None}


class Transition(str, Enum):
    """The lifecycle_msgs/Transition labels a client asks for (ros2 lifecycle set)."""

    CONFIGURE = "configure"
    CLEANUP = "cleanup"
    ACTIVATE = "activate"
    DEACTIVATE = "deactivate"
    SHUTDOWN = "shutdown"


#: primary state -> {transition: goal state} (the standard machine, error processing aside)
TRANSITIONS: dict[str, dict[Transition, str]] = {
    UNCONFIGURED: {Transition.CONFIGURE: INACTIVE, Transition.SHUTDOWN: FINALIZED},
    INACTIVE: {Transition.CLEANUP: UNCONFIGURED, Transition.ACTIVATE: ACTIVE,
               Transition.SHUTDOWN: FINALIZED},
    ACTIVE: {Transition.DEACTIVATE: INACTIVE, Transition.SHUTDOWN: FINALIZED},
    FINALIZED: {},
}


class LifecycleRefused(ValueError):
    """A transition the state does not have (the service answers success=false)."""


@dataclass(frozen=True)
class ZeroCommand:
    """A 0 V command that answers no sample: send it now with this stamp."""

    stamp_ns: int
    why: str


class _PrimaryStates:
    """The standard state machine both kinds of managed node share (TRANSITIONS)."""

    def __init__(self) -> None:
        self.state = UNCONFIGURED
        #: plain attributes, not properties: read twice per sample on the hot path
        self.drives = False       # active: the node drives (valve law, plant, road, rig)
        self.configured = False   # inactive or active
        self.activations = 0

    def _go(self, transition: Transition) -> str:
        """Take `transition`; the state it left."""
        was = self.state
        goal = TRANSITIONS[was].get(transition)
        if goal is None:
            raise LifecycleRefused(f"{transition.value} is not a transition of state {was!r}")
        self._set(goal)
        return was

    def _set(self, state: str) -> None:
        self.state = state
        self.drives = state == ACTIVE
        self.configured = state in (INACTIVE, ACTIVE)

    def configure(self) -> None:
        self._go(Transition.CONFIGURE)

    def activate(self) -> None:
        self._go(Transition.ACTIVATE)
        self.activations += 1


class ValveStates(_PrimaryStates):
    """The valve's side of the lifecycle: which state, what an answer is, when 0 V is due.

    The node calls the transition methods from its transition callbacks and
    `answer()` for every sample its input guard let through; `poll(now)`
    after every wake-up says whether a held 0 V is due. Time is passed in
    (steady ns in realtime, sim ns in lockstep), so tests use a fake clock.
    """

    def __init__(self, dt_ns: int, hold_period_ns: int) -> None:
        if dt_ns <= 0:
            raise ValueError(f"dt_ns: {dt_ns!r} must be positive")
        if hold_period_ns <= 0:
            raise ValueError(f"hold_period_ns: {hold_period_ns!r} must be positive")
        super().__init__()
        self.dt_ns = dt_ns
        self.hold_period_ns = hold_period_ns
        self.zero_answers = 0      # samples answered 0 V because not active
        self.held_zeros = 0        # 0 V commands repeated without samples
        self._last_stamp_ns: int | None = None  # newest command's stamp (answer or 0 V)
        self._last_sent_ns: int | None = None   # when a command last went out

    # -- transitions (configure; activate: the caller resets the law before the next
    # sample) -------------------------------------------------------------------
    def cleanup(self) -> None:
        self._go(Transition.CLEANUP)
        self._last_stamp_ns = self._last_sent_ns = None

    def deactivate(self, now_ns: int) -> ZeroCommand:
        self._go(Transition.DEACTIVATE)
        return self._zero(now_ns, "deactivated")

    def shutdown(self, now_ns: int) -> ZeroCommand | None:
        """Finalized from any primary state; a 0 V first if a publisher exists (configured)."""
        was = self._go(Transition.SHUTDOWN)
        return None if was == UNCONFIGURED else self._zero(now_ns, "shut down")

    def error(self, now_ns: int) -> ZeroCommand | None:
        """An error (while active, or in a transition): the fail-safe 0 V, then unconfigured.

        Error processing ends in unconfigured (on_error's SUCCESS): the node
        releases what configure made and a new configure starts over.
        """
        was = self.state
        self._set(UNCONFIGURED)
        zero = None if was in (UNCONFIGURED, FINALIZED) else self._zero(now_ns, "error")
        self._last_stamp_ns = self._last_sent_ns = None
        return zero

    # -- commands ---------------------------------------------------------------
    def answer(self, stamp_ns: int, law_output: float | None, now_ns: int) -> float:
        """The voltage that answers the sample stamped `stamp_ns`: the law's, or 0 V.

        `law_output` is None when the law was not run (not active).
        """
        if not self.configured:
            raise LifecycleRefused(f"no valve command in state {self.state!r}")
        self._last_stamp_ns = stamp_ns
        self._last_sent_ns = now_ns
        if self.drives and law_output is not None:
            return law_output
        self.zero_answers += 1
        return 0.0

    def poll(self, now_ns: int) -> ZeroCommand | None:
        """Inactive and no command for `hold_period`: repeat the 0 V (None otherwise)."""
        if self.state != INACTIVE or self._last_sent_ns is None:
            return None
        if now_ns - self._last_sent_ns < self.hold_period_ns:
            return None
        self.held_zeros += 1
        return self._zero(now_ns, "held")

    def next_deadline_ns(self) -> int | None:
        """When poll() may next send (the loop sleeps until then at most)."""
        if self.state != INACTIVE or self._last_sent_ns is None:
            return None
        return self._last_sent_ns + self.hold_period_ns

    def _zero(self, now_ns: int, why: str) -> ZeroCommand:
        elapsed = 0 if self._last_sent_ns is None else now_ns - self._last_sent_ns
        stamp = failsafe_stamp_ns(self._last_stamp_ns, elapsed, self.dt_ns)
        self._last_stamp_ns = stamp
        self._last_sent_ns = now_ns
        return ZeroCommand(stamp, why)


class HardwareStates(_PrimaryStates):
    """The lifecycle state of a node that is the loop's hardware: plant, rig_adapter, road.

    What the states mean is ros2_control's for a hardware component
    (docs/NODES.md "Lifecycle"): unconfigured, the parameters are not applied
    (nothing built, no publishers); inactive, configured and reading its
    inputs, but not driving (the plant does not step, the road does not
    advance, the rig is told nothing but 0 V); active, running. The node
    reads `drives` where it would drive; the transitions only flip it, so a
    deactivate takes effect at the node's next look at it (within a tick).
    """

    def __init__(self) -> None:
        super().__init__()
        self.deactivations = 0

    def cleanup(self) -> None:
        self._go(Transition.CLEANUP)

    def deactivate(self) -> None:
        self._go(Transition.DEACTIVATE)
        self.deactivations += 1

    def shutdown(self) -> str:
        """Finalized from any primary state; the state it left."""
        return self._go(Transition.SHUTDOWN)

    def error(self) -> str:
        """Error processing ends in unconfigured (the node releases what configure made)."""
        was = self.state
        self._set(UNCONFIGURED)
        return was

    def values(self) -> dict[str, object]:
        """The /diagnostics values of the state."""
        return {"lifecycle_state": self.state, "activations": self.activations,
                "deactivations": self.deactivations}


__all__ = ["ACTIVE", "FINALIZED", "HardwareStates", "INACTIVE", "LifecycleRefused",
           "PRIMARY_STATES", "TRANSITIONS", "Transition", "UNCONFIGURED", "VALVE_IN_STATE",
           "ValveStates", "ZeroCommand"]
