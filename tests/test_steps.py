"""The adapter between the stages: the spec's tuning as the tuning's options, a log's meta as the store's record."""

from dataclasses import replace

from flows import steps
from flows.spec import parse_spec
from ingest.meta import LogMeta


def test_the_specs_tuning_becomes_the_tunings_options():
    spec = parse_spec(
        {
            "experiment": [
                {
                    "loop": "pitch-attitude",
                    "tuning": {
                        "refine": False,
                        "oe": {"nb": 4, "nf": 3},
                        "inner": {"reference": {"wn": "auto", "zeta": 0.6, "bounds": [20, 90]}},
                        "outer": {"reference": {"wn": 30.0, "zeta": 0.7, "pole": 30.0, "delay": 0.02},
                                  "weight": {"butterworth_order": 9, "cutoff": 200.0}},
                    },
                }
            ]
        }
    )  # fmt: skip
    o = steps.cascade_options(spec.experiments[0].tuning)
    assert (o.method, o.refine, o.oe, o.instrument) == ("vrft", False, (4, 3), None)
    assert o.inner.wn is None and o.inner.zeta == 0.6 and o.inner.bounds == (20, 90)  # "auto": searched
    assert (o.outer.wn, o.outer.pole, o.outer.delay) == (30.0, 30.0, 0.02) and o.outer_weight == (9, 200.0)
    default = steps.cascade_options(parse_spec({"experiment": [{"loop": "x-position"}]}).experiments[0].tuning)
    assert default.inner is None and default.outer is None and default.refine  # the automatic models


def test_a_logs_meta_becomes_the_stores_record():
    meta = LogMeta.from_document(
        {
            "sha256": "ab" * 32,
            "log_id": "ab" * 8,
            "aircraft_id": "uuid-1",
            "source_path": "a.ulg",
            "start_utc": "2026-06-01T12:00:00+00:00",
            "start_utc_source": "time_ref_utc",
            "configuration": {"fingerprint": "f" * 16, "attributes": {"payload": "camera"}},
            "px4_version": "v1.15.0",
            "format": "ulog",
            "quality": {"dropouts": 0},
        }
    )
    rec = steps.log_record(meta, aircraft_name="bravo")
    assert (rec.sha256, rec.aircraft_id, rec.aircraft_name, rec.format) == ("ab" * 32, "uuid-1", "bravo", "ulog")
    assert rec.lake_path == f"logs/{'ab' * 8}" and rec.configuration.attributes == {"payload": "camera"}
    assert rec.configuration.valid_from.isoformat() == "2026-06-01T12:00:00+00:00"
    assert steps.log_record(replace(meta, start_utc=None)).configuration is None  # no time, no validity
