"""A check for any stateful system: its state lives in the Context, nowhere else.

`assert_state_lives_in_the_context(diagram, probe, times, prepare)` runs the diagram four ways and
asks for bit-identical probes at each of `times`:
  1. one context alone;
  2. two fresh contexts advanced alternately, one step each (anything kept on a system or shared
     between contexts shows up as one disturbing the other);
  3. the first context reset with `diagram.SetDefaultContext` (time back to 0), `prepare`d again and
     re-run through `Simulator.Initialize`;
  4. a run on a further fresh context by a new Simulator.

`probe(diagram, root_context)` returns what to compare (numbers, arrays, poses, strings, in any
nesting of lists and tuples); `prepare(diagram, root_context)` fixes input values and sets initial
state on a fresh or reset context. The probes must change between the first and the last time
(a check of a system that does nothing proves nothing).
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator


def _plain(value):
    """A comparable copy: Drake's Eval results are references into the context's cache."""
    if isinstance(value, RigidTransform):
        return value.GetAsMatrix4().copy()
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.copy()
    if hasattr(value, "CopyToVector"):
        return value.CopyToVector()
    return value


def _assert_same(a, b, where: str):
    if isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b, err_msg=where)
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def _differs(a, b) -> bool:
    if isinstance(a, list):
        return any(_differs(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        return not np.array_equal(a, b)
    return a != b


def _record(simulator, diagram, probe, times):
    out = []
    for t in times:
        simulator.AdvanceTo(t)
        out.append(_plain(probe(diagram, simulator.get_context())))
    return out


def _fresh_simulator(diagram, prepare):
    context = diagram.CreateDefaultContext()
    prepare(diagram, context)
    simulator = Simulator(diagram, context)
    simulator.Initialize()
    return simulator


def assert_state_lives_in_the_context(diagram, probe, times, prepare=lambda diagram, context: None):
    """See the module docstring. Returns the probes of the run alone (for further asserts)."""
    alone_simulator = _fresh_simulator(diagram, prepare)
    alone = _record(alone_simulator, diagram, probe, times)
    assert _differs(alone[0], alone[-1]), (
        "the probes never change over `times`, so this check would prove nothing: drive the "
        "system (inputs, scripts) so that its state changes")

    first, second = _fresh_simulator(diagram, prepare), _fresh_simulator(diagram, prepare)
    for k, t in enumerate(times):
        for name, simulator in (("first", first), ("second", second)):
            simulator.AdvanceTo(t)
            _assert_same(_plain(probe(diagram, simulator.get_context())), alone[k],
                         f"{name} of two alternating contexts, t={t}")

    context = alone_simulator.get_mutable_context()
    diagram.SetDefaultContext(context)
    context.SetTime(0.0)
    prepare(diagram, context)
    alone_simulator.Initialize()
    _assert_same(_record(alone_simulator, diagram, probe, times), alone,
                 "run again after SetDefaultContext")

    _assert_same(_record(_fresh_simulator(diagram, prepare), diagram, probe, times), alone,
                 "run on a fresh context")
    return alone
