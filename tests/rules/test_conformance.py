"""The horizon-rule conformance suite: every rule in ``sahorizon.rules.RULES`` must pass it."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from sahorizon.policies.base import SamplingTrace
from sahorizon.rules import RULES, HorizonDecision, RuleSpec, get_rule, rule_from_dict

from .helpers import DIMS, T_H, make_forecaster


@pytest.fixture(scope="module")
def forecaster_dir(tmp_path_factory):
    return make_forecaster(tmp_path_factory.mktemp("forecaster") / "f")


def examples(forecaster_dir) -> dict[str, list[RuleSpec]]:
    """Specs of every registered rule at a few settings (a new rule adds its own here)."""
    from sahorizon.rules import DVACSpec, FixedSpec, NearFarSpec, OracleSpec, RandomSpec, SASpec

    f = str(forecaster_dir)
    return {
        "fixed": [FixedSpec(1), FixedSpec(3), FixedSpec(T_H)],
        "sa": [SASpec(f, 0.0), SASpec(f, 3.0), SASpec(f, 1e9), SASpec(f, 2.0, gamma=1.0, t_min=2)],
        "random": [RandomSpec((1, 2, 8)), RandomSpec((T_H,))],
        "dvac": [DVACSpec(0.0), DVACSpec(0.5, window=3), DVACSpec(1e9, t_min=2), DVACSpec(1e-3, samples=3)],
        "oracle": [OracleSpec(2.0), OracleSpec(0.0, radius=0.5), OracleSpec(3.0, far=6.0, radius=10.0, open_only=False),
                   OracleSpec(2.0, radius=3.0, lookahead=False)],
        "near_far": [NearFarSpec(2.0, 6.0), NearFarSpec(1, float(T_H), radius=10.0),
                     NearFarSpec(2.0, 6.0, radius=3.0, lookahead=True, open_only=True)],
    }


def test_every_registered_rule_has_examples(forecaster_dir):
    assert set(examples(forecaster_dir)) == set(RULES)


def _all(forecaster_dir):
    return [spec for specs in examples(forecaster_dir).values() for spec in specs]


def test_rule_conformance(forecaster_dir):
    """Every rule: T_a in [1, T_H], pure (same input, same answer), logs are JSON, the trace is optional;
    every spec: frozen, registered under its name, and round-trips through its dict."""
    rng = np.random.default_rng(0)
    chunk = rng.normal(size=(T_H, 7))
    history = {k: rng.normal(size=(2, d)) for k, d in DIMS.items()}
    sampler_trace = SamplingTrace(rng.normal(size=(3, 1, T_H, 7)))

    def trace_for(rule) -> SamplingTrace | None:  # what the executor hands it (execution.ChunkExecutor._draw)
        n = int(getattr(rule, "trace_samples", 1))
        if n > 1:
            return SamplingTrace(rng.normal(size=(n, 1, T_H, 7)), {"ensemble": n, "executed": 0})
        return sampler_trace if rule.needs_trace else None

    for spec in _all(forecaster_dir):
        assert RULES[spec.name] is type(spec) and get_rule(spec.name) is type(spec)
        assert spec.calibration in ("none", "threshold", "matched")
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(spec, dataclasses.fields(spec)[0].name, None)
        assert rule_from_dict(json.loads(json.dumps(spec.to_dict()))) == spec
        for seed in (0, 7):
            rule = spec.build(seed)
            trace = trace_for(rule)
            first = rule.decide(chunk, history, trace)
            second = rule.decide(chunk, history, trace)
            assert isinstance(first, HorizonDecision), spec
            assert 1 <= first.exec_horizon <= T_H, spec
            assert first == second, spec
            json.dumps(dict(first.info))
        if spec.calibration == "threshold":
            low, high = spec.with_threshold(0.0).build(), spec.with_threshold(1e12).build()
            given = trace_for(low)
            assert low.decide(chunk, history, given).exec_horizon <= high.decide(chunk, history, given).exec_horizon
            assert low.decide(chunk, history, given).exec_horizon >= spec.min_exec_horizon
            assert spec.with_threshold(5.0).threshold == 5.0
        if spec.calibration == "matched":
            assert spec.matched_to in RULES
            assert set(spec.matched((2, 3)).build().decide(chunk, history).exec_horizon for _ in range(3)) <= {2, 3}


def test_unknown_rule_names_get_a_did_you_mean():
    with pytest.raises(ValueError, match="did you mean 'fixed'"):
        get_rule("fixd")
    with pytest.raises(ValueError, match="known: fixed, sa, random"):
        rule_from_dict({"name": "dehp"})
    with pytest.raises(ValueError, match="has no field 'horizon'"):
        rule_from_dict({"name": "fixed", "horizon": 3})
