"""Every message class is built by ``messages._direct_init``: the signature, defaults and
default factories of the ``__init__`` that ``dataclasses`` writes, the fields in field order,
and instances as frozen, comparable and picklable as before."""

from __future__ import annotations

import dataclasses
import inspect
import pickle

import numpy as np
import pytest

from fsactors import messages as m

# (messages.py's own: a subclass defined elsewhere keeps the dataclass __init__)
CLASSES = [c for c in (*m._message_classes(m.Message), m.CanFrame) if c.__module__ == m.__name__]


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b)
    return type(a) is type(b) and a == b


def _required(cls) -> dict:
    return {f.name: 1.0 if f.name == "stamp" else 7
            for f in dataclasses.fields(cls)
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING}


def test_every_message_class_is_built_directly():
    assert {c for c in vars(m).values()
            if isinstance(c, type) and dataclasses.is_dataclass(c)} == set(CLASSES)
    for cls in CLASSES:
        assert cls.__init__.__code__.co_filename == "<string>" and \
            cls.__init__.__qualname__ == f"{cls.__qualname__}.__init__", cls


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_signature_defaults_and_factories_are_the_dataclass_ones(cls):
    fields = dataclasses.fields(cls)
    params = list(inspect.signature(cls.__init__).parameters.values())[1:]
    assert [p.name for p in params] == [f.name for f in fields]
    a, b = cls(**_required(cls)), cls(**_required(cls))
    for f, p in zip(fields, params):
        if f.default is not dataclasses.MISSING:
            assert p.default is f.default and getattr(a, f.name) is f.default
        elif f.default_factory is not dataclasses.MISSING:
            made = f.default_factory()
            assert _same(getattr(a, f.name), made), f.name
            if isinstance(made, (np.ndarray, list, dict)):  # a fresh one per instance
                assert getattr(a, f.name) is not getattr(b, f.name)
        else:
            assert p.default is inspect.Parameter.empty
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.stamp = 2.0  # (CanFrame: any field)
    with pytest.raises(TypeError):
        cls(*[0] * (len(fields) + 1))


def test_positional_and_keyword_construction_agree_and_round_trip():
    hb = dict(stamp=1.5, trace=(("imu", 1.0),), node="ekf", seq=3,
              lifecycle=m.Lifecycle.ACTIVE, ok=False, proc_p50_ms=0.25, drops=2,
              input_age_s=(("imu", 0.01),), extra=(("resets", 0),))
    by_name = m.Heartbeat(**hb)
    in_order = m.Heartbeat(*[hb.get(f.name, f.default) for f in dataclasses.fields(m.Heartbeat)])
    assert by_name == in_order and m.digest(by_name) == m.digest(in_order)
    assert by_name.last_error == "" and by_name.proc_p99_ms == 0.0
    back = pickle.loads(pickle.dumps(by_name, protocol=5))
    assert back == by_name and m.digest(back) == m.digest(by_name)
    assert dataclasses.replace(by_name, seq=4).seq == 4 and by_name.seq == 3
    state = m.VehicleState(2.0, (), 1.0, 2.0)
    assert (state.x, state.y, state.yaw) == (1.0, 2.0, 0.0) and np.array_equal(state.cov, np.eye(4))
    assert m.CanFrame(5, b"\x01") == m.CanFrame(arbitration_id=5, data=b"\x01", timestamp=0.0)
