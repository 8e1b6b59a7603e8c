"""The generated fast constructors build the same frozen values as the dataclass constructors."""

import dataclasses

import pytest

from quadinv_mav.control.fastinit import fast_constructor
from quadinv_mav.control.types import ControlOutput, Reference


def test_fast_reference_equals_the_dataclass_constructor():
    vals = ((1.0, 2.0, 3.0), (0.1, 0.2, 0.3), (0.0, 0.0, -1.0), (1e-3, 0.0, 0.0),
            (0.0, 2e-3, 0.0), 0.5, -0.25, 0.125)
    fast = fast_constructor(Reference)(*vals)
    assert fast == Reference(*vals)
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.psi_rad = 1.0  # type: ignore[misc]


def test_fast_control_output_takes_every_field_positionally():
    names = [f.name for f in dataclasses.fields(ControlOutput)]
    vals = [float(i) for i in range(len(names))]
    out = fast_constructor(ControlOutput)(*vals)
    assert [getattr(out, n) for n in names] == vals
    with pytest.raises(TypeError):
        fast_constructor(ControlOutput)(*vals[:-1])


def test_fast_constructor_refuses_classes_without_slots():
    @dataclasses.dataclass(frozen=True)
    class Plain:
        a: float

    with pytest.raises(TypeError, match="slotted"):
        fast_constructor(Plain)
