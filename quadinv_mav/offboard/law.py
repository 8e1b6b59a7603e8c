"""Pipeline stage 3: StateEstimate + Reference -> the control law's output (or a fault).

``DynamicInversionController.update(t_s, state, ref)`` (``quadinv_mav.control``, NWU/FLU, the
paper's angles; thrust u in N, generalised torque tau in N m) is the law itself; this stage
only turns its refusals (a bad input) and a non-finite output into a fault reason, which the
flight posts to the sequence as ``ControllerFault``. ``t_s`` is the mission's time (the law's
own integrators and observer run on it). Pure; the place of online estimators that correct
the law's model between the estimate and the update.
"""

from __future__ import annotations

from typing import Protocol

from quadinv_mav.control.types import ControlOutput, Reference, State
from quadinv_mav.errors import QuadinvError
from quadinv_mav.offboard.output import finite_output


class ControlLaw(Protocol):
    def update(self, t_s: float, state: State, ref: Reference) -> ControlOutput: ...

    def reset(self) -> None: ...


def control(law: ControlLaw, t_s: float, state: State, ref: Reference) -> ControlOutput | str:
    """The law's output, or why there is none (a fault reason)."""
    try:
        out = law.update(t_s, state, ref)
    except QuadinvError as exc:
        return f"controller refused its input: {exc}"
    if not finite_output(out):
        return "controller output not finite"
    return out
