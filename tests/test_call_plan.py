"""The master's call plan, made from variable descriptions alone (no FMU loaded).

A plant-like and a controller-like slave, with Real, Integer, Boolean and String
variables; value references repeat across types, as FMI 2.0 allows (each type has its own
reference space), so a plan that keyed by reference alone would mix them up.
"""

from __future__ import annotations

import pytest

from cosim.master.connections import Connection
from cosim.master.plan import Get, Set, Source, VariableTypeError, VarInfo, plan_calls


def _vars(*rows):
    return {name: VarInfo(name, vr, typ, causality, variability)
            for name, vr, typ, causality, variability in rows}


VARIABLES = {
    "plant": _vars(
        ("E", 0, "Real", "input", "continuous"),
        ("theta1", 1, "Real", "output", "continuous"),
        ("omega1", 2, "Real", "output", "continuous"),
        ("tau_a", 3, "Real", "output", "continuous"),
        ("current", 4, "Real", "output", "continuous"),  # depends on E at the same instant
        ("theta1_limit", 5, "Real", "parameter", "fixed"),
        ("start_at_equilibrium", 0, "Boolean", "parameter", "fixed"),  # vr 0 as E
        ("mode_out", 1, "Integer", "output", "discrete"),
        ("label", 0, "String", "parameter", "fixed"),
    ),
    "controller": _vars(
        ("theta1", 0, "Real", "input", "continuous"),
        ("omega1", 1, "Real", "input", "continuous"),
        ("tau_a", 2, "Real", "input", "continuous"),
        ("E", 3, "Real", "output", "continuous"),
        ("s", 4, "Real", "output", "continuous"),
        ("law", 3, "Integer", "parameter", "fixed"),  # vr 3 as E
        ("mode", 4, "Integer", "input", "discrete"),
    ),
}
FEED = {
    "plant": {"theta1": set(), "omega1": set(), "tau_a": set(), "current": {"E"},
              "mode_out": set()},
    "controller": {"E": {"theta1", "omega1", "tau_a"}, "s": {"theta1", "omega1", "tau_a"}},
}
CONNECTIONS = [  # in evaluation order: plant outputs first
    Connection("plant", "theta1", "controller", "theta1"),
    Connection("plant", "omega1", "controller", "omega1"),
    Connection("plant", "tau_a", "controller", "tau_a"),
    Connection("plant", "mode_out", "controller", "mode"),
    Connection("controller", "E", "plant", "E"),
]
RECORD = {
    "plant": ["theta1", "current", "theta1_limit", "start_at_equilibrium", "E"],
    "controller": ["law", "mode", "s"],
}


def test_gauss_seidel_plan_groups_calls_by_type_and_places_each_recorded_value():
    plan = plan_calls(VARIABLES, FEED, CONNECTIONS, RECORD, "gauss-seidel")
    assert plan.exchange == (
        Get("plant", "Real", (1, 2, 3, 5), 1),  # connections + theta1_limit (a parameter)
        Set("controller", "Real", (0, 1, 2), 1),
        Get("plant", "Integer", (1,), 0),  # an Integer connection: its own get and set
        Set("controller", "Integer", (4,), 0),
        Get("controller", "Real", (3, 4), 5),  # E + s (nothing is set after this get)
        Set("plant", "Real", (0,), 5),
    )
    assert plan.recording == (  # made at recorded points only
        Get("plant", "Real", (4,), 7),  # current depends on E, set after the plant's get
        Get("plant", "Boolean", (0,), 0),
        Get("controller", "Integer", (3,), 1),  # law, not the Real E of the same vr
    )
    assert plan.sources == (
        Source("Real", 1),  # plant.theta1
        Source("Real", 7),  # plant.current
        Source("Real", 4),  # plant.theta1_limit
        Source("Boolean", 0),  # plant.start_at_equilibrium
        Source("Real", 5),  # plant.E: the value the exchange sets, from the controller's get
        Source("Integer", 1),  # controller.law
        Source("Integer", 0),  # controller.mode: the value set, from the plant's get
        Source("Real", 6),  # controller.s
    )
    assert dict(plan.sizes) == {"Real": 8, "Integer": 2, "Boolean": 1}  # Real 0: the time


def test_jacobi_plan_makes_every_get_before_any_set():
    plan = plan_calls(VARIABLES, FEED, CONNECTIONS, RECORD, "jacobi")
    kinds = [type(op).__name__ for op in plan.exchange]
    assert kinds == ["Get", "Get", "Get", "Set", "Set", "Set"]
    assert plan.exchange[2] == Get("controller", "Real", (3,), 5)  # E only
    # controller.s depends on the inputs set after the controller's get: read once more,
    # like plant.current
    assert plan.recording == (Get("plant", "Real", (4,), 6), Get("plant", "Boolean", (0,), 0),
                              Get("controller", "Integer", (3,), 1),
                              Get("controller", "Real", (4,), 7))
    assert plan.sources[-1] == Source("Real", 7)


def test_default_recording_adds_no_call():
    """Outputs that depend on no later input ride on the connections' gets: the exchange
    stays four calls (two gets, two sets) and nothing is read at recorded points."""
    connections = [c for c in CONNECTIONS if c.src_var != "mode_out"]
    plan = plan_calls(VARIABLES, FEED, connections,
                      {"plant": ["theta1", "omega1", "E"], "controller": ["E", "s", "theta1"]})
    assert len(plan.exchange) == 4 and plan.recording == ()


def test_connection_between_types_is_rejected_with_both_names():
    bad = [*CONNECTIONS, Connection("plant", "theta1", "controller", "law")]
    with pytest.raises(VariableTypeError, match=r"plant\.theta1 is Real, controller\.law is Integer"):
        plan_calls(VARIABLES, FEED, bad, {})


@pytest.mark.parametrize(("record", "error", "match"), [
    ({"plant": ["label"]}, VariableTypeError, r"plant\.label: type String is not supported"),
    ({"controller": ["nope"]}, KeyError, r"controller: no variable named 'nope'"),
])
def test_bad_recorded_variable_is_rejected_with_its_name(record, error, match):
    with pytest.raises(error, match=match):
        plan_calls(VARIABLES, FEED, CONNECTIONS, record)


def test_connection_of_unsupported_type_is_rejected():
    variables = {**VARIABLES, "controller": {**VARIABLES["controller"],
                                             "tag": VarInfo("tag", 9, "String", "input", None)}}
    with pytest.raises(VariableTypeError, match=r"plant\.label: type String"):
        plan_calls(variables, FEED, [Connection("plant", "label", "controller", "tag")], {})
