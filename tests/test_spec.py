"""The spec file: every validation error with its key path, all at once; the lookup order; round trips."""

import json
from dataclasses import asdict

import pytest

from flows.spec import SpecError, experiment_from_dict, find_spec, load_spec, parse_spec

GOOD = """
[[experiment]]
loop = "pitch-attitude"
kind = "open-loop"
window = [5.0, 65.0]
sample_time = 0.004

[experiment.tuning]
instrument = "oe"
oe = { nb = 4, nf = 4 }
inner.reference = { wn = 56.0, zeta = 0.33, delay = 0.02 }
outer.reference = { wn = "auto", zeta = 0.52, bounds = [10.0, 80.0] }
outer.weight = { butterworth_order = 9, cutoff = 200.0 }

[aircraft]
name = "Alpha"
attributes = { mass_kg = 0.233, payload = "none" }

[[mocap]]
file = "take-03.csv"
body = "drone"
units = "mm"
up = "y"
"""


def test_the_architecture_example_parses_into_typed_values(tmp_path):
    path = tmp_path / "ddtune.toml"
    path.write_text(GOOD)
    spec = load_spec(path)
    e = spec.experiments[0]
    assert (e.loop, e.kind, e.window, e.sample_time) == ("pitch-attitude", "open-loop", (5.0, 65.0), 0.004)
    assert e.tuning.oe == (4, 4) and e.tuning.inner.reference.wn == 56.0 and e.tuning.outer.reference.wn == "auto"
    assert e.tuning.outer.reference.bounds == (10.0, 80.0) and e.tuning.outer.weight.cutoff == 200.0
    assert spec.attributes == {"mass_kg": 0.233, "payload": "none"} and spec.aircraft_name == "Alpha"
    assert spec.mocap[0].units == "mm" and spec.path == path
    assert experiment_from_dict(json.loads(json.dumps(asdict(e)))) == e  # the flows' JSON round trip
    assert load_spec(path).digest == spec.digest


@pytest.mark.parametrize(
    ("document", "problem"),
    [
        ({"experiment": [{"loop": "pitch"}]}, "experiment[0].loop: 'pitch' is not one of"),
        ({"experiment": [{"kind": "open-loop"}]}, "experiment[0].loop: missing"),
        ({"experiment": [{"loop": "x-position", "kind": "sideways"}]}, "experiment[0].kind: 'sideways' is not one of"),
        ({"experiment": [{"loop": "x-position", "window": [9, 5]}]}, "experiment[0].window: must be [start, end]"),
        ({"experiment": [{"loop": "pitch-attitude", "source": "mocap"}]}, "experiment[0].source: 'mocap' is for"),
        (
            {"experiment": [{"loop": "pitch-attitude", "tuning": {"inner": {"reference": {"wn": -1, "zeta": 0.5}}}}]},
            'experiment[0].tuning.inner.reference.wn: must be > 0 (rad/s) or "auto"',
        ),
        (
            {"experiment": [{"loop": "pitch-attitude", "tuning": {"oe": {"nb": 0}}}]},
            "experiment[0].tuning.oe.nb: must be a whole number from 1 to 20",
        ),
        (
            {"experiment": [{"loop": "pitch-attitude", "tuning": {"instrument": "magic"}}]},
            "experiment[0].tuning.instrument: 'magic' is not one of",
        ),
        ({"experiment": [{"loop": "pitch-attitude", "wndow": [1, 2]}]}, "experiment[0].wndow: unknown key"),
        ({"aircraft": {"attributes": {"mass_kg": [1]}}}, "aircraft.attributes.mass_kg: must be a string, number"),
        ({"mocap": [{"units": "inch"}]}, "mocap[0].units: 'inch' is not one of m, mm"),
        ({"drift": {"threshold": -1}}, "drift.threshold: must be >= 0"),
        ({"experiments": []}, "experiments: unknown key"),
    ],
)
def test_every_problem_names_its_key_path(document, problem):
    with pytest.raises(SpecError) as info:
        parse_spec(document, source="f.toml")
    assert any(p.startswith(problem) for p in info.value.problems), info.value.problems
    assert str(info.value).startswith("f.toml: ")


def test_all_problems_are_reported_at_once():
    with pytest.raises(SpecError) as info:
        parse_spec({"experiment": [{"loop": "nope", "kind": "nope"}, {"loop": "x-position", "sample_time": 0}]})
    assert len(info.value.problems) == 3


def test_a_file_that_is_not_toml_says_so(tmp_path):
    bad = tmp_path / "ddtune.toml"
    bad.write_text("[experiment\nloop = ")
    with pytest.raises(SpecError, match=r"ddtune.toml: not valid TOML"):
        load_spec(bad)


def test_lookup_order_explicit_then_beside_the_log_then_nearest_folder(tmp_path):
    fleet = tmp_path / "fleet"
    day = fleet / "alpha" / "day1"
    day.mkdir(parents=True)
    log = day / "flight.ulg"
    log.write_bytes(b"")
    assert find_spec(log) is None
    (fleet / "ddtune.toml").write_text("")
    assert find_spec(log) == fleet / "ddtune.toml"  # the fleet folder's applies to every log below it
    (fleet / "alpha" / "ddtune.toml").write_text("")
    assert find_spec(log) == fleet / "alpha" / "ddtune.toml"  # the nearest one wins
    (day / "flight.ddtune.toml").write_text("")
    assert find_spec(log) == day / "flight.ddtune.toml"  # <log>.ddtune.toml beside the log before any folder's
    assert find_spec(log, tmp_path / "other.toml") == tmp_path / "other.toml"  # --spec before everything
