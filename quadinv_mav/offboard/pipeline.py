"""The control step as a pipeline of pure stages (no clock, no I/O; the flight passes t).

    telemetry samples --estimate.latest_estimate--> StateEstimate (NED position, FRD rates,
        the controller's NWU state)
    ReferenceStage.at(t) --> ReferenceSample (Reference NWU, its position NED)
    law.control(DynamicInversionController) --> ControlOutput (u N, tau N m on the paper's
        angles) or a fault reason
    output mapper (RatesMapper / ActuatorsMapper) --> Setpoint (body rates FRD rad/s and
        normalized thrust, or normalized FRD torques)

:class:`ControlPipeline` runs the last three for one tick; the flight builds the estimate
first, because the safety supervisor and the mission monitor read the same estimate and post
their events to the sequence before the controller runs (``offboard/flight.py`` ``_compute``).
Listeners (``offboard/reporting.py``) receive each :class:`StepOutput`.
"""

from __future__ import annotations

from typing import NamedTuple

from quadinv_mav.control.types import ControlOutput
from quadinv_mav.offboard.estimate import StateEstimate
from quadinv_mav.offboard.law import ControlLaw, control
from quadinv_mav.offboard.output import ActuatorsMapper, RatesMapper, Setpoint
from quadinv_mav.offboard.reference import ReferenceSample, ReferenceStage

_new = tuple.__new__


class StepOutput(NamedTuple):
    """One controlled tick: what each stage produced."""

    t_s: float
    estimate: StateEstimate
    reference: ReferenceSample
    output: ControlOutput
    setpoint: Setpoint


class ControlPipeline:
    """reference -> law -> output mapping for one tick."""

    def __init__(self, law: ControlLaw, mapper: RatesMapper | ActuatorsMapper) -> None:
        self.law = law
        self.mapper = mapper

    def reset(self) -> None:
        """Forget what the law's integrators and observer learnt (at lift-off)."""
        self.law.reset()

    def step(self, t_s: float, t_law_s: float, estimate: StateEstimate,
             reference: ReferenceStage, t_traj_s: float | None = None) -> StepOutput | str:
        """The tick at flight time ``t_s`` (``t_law_s``: the law's own time, the mission's;
        ``t_traj_s``: ``reference.elapsed(t_s)`` when the caller has it); a fault reason when
        the law gives no usable output. ``estimate.state`` must exist."""
        state = estimate.state
        assert state is not None
        ref = reference.sample(reference.elapsed(t_s) if t_traj_s is None else t_traj_s)
        out = control(self.law, t_law_s, state, ref.ref)
        if isinstance(out, str):
            return out
        sp = self.mapper.map(out, state.eta_rad, estimate.omega_frd_rad_s)
        return _new(StepOutput, (t_s, estimate, ref, out, sp))
