"""The fleet flows in process under ``prefect_test_harness``: a backfill's exact store, a retune of what arrived."""

from __future__ import annotations

import shutil
from datetime import UTC, datetime
from pathlib import Path

import pytest
import sqlalchemy as sa

from flows.config import Settings
from simulate.logs import write_scenario

pytestmark = pytest.mark.slow  # end to end: the full suite only (README's test command)

PITCH_CASCADE = ("MC_PITCH_P", "MC_PITCHRATE_P", "MC_PITCHRATE_I", "MC_PITCHRATE_D", "MC_PITCHRATE_K")
UUIDS = {"alpha": "a1" * 12, "bravo": "b2" * 12, "charlie": "c3" * 12}


def _flight(root: Path, name: str, day: int, seed: int) -> Path:
    start = datetime(2026, 6, day, 12, tzinfo=UTC)
    folder = root / name / f"day{day}"
    write_scenario("inflight-torque", folder, seed=seed, duration=30.0, sys_uuid=UUIDS[name], start_utc=start)
    (folder / "inflight-torque.truth.json").unlink()
    return folder / "inflight-torque.ulg"


@pytest.fixture(scope="module")
def fleet(tmp_path_factory) -> tuple[Path, Path]:
    """(a fleet folder: three aircraft, a copy, random bytes, a header-only ULog; the next day's flights)."""
    root, later = tmp_path_factory.mktemp("fleet"), tmp_path_factory.mktemp("later")
    first = _flight(root, "alpha", 1, 41)
    _flight(root, "bravo", 1, 42)
    third = _flight(root, "charlie", 1, 43)
    (root / "alpha" / "resent").mkdir()
    shutil.copy(first, root / "alpha" / "resent" / "copy.ulg")
    (root / "bravo" / "noise.ulg").write_bytes(bytes(range(256)) * 8)
    (root / "charlie" / "header-only.ulg").write_bytes(third.read_bytes()[:4000])
    _flight(later, "alpha", 2, 44)
    _flight(later, "charlie", 2, 45)
    (later / "charlie" / "day2" / "ddtune.toml").write_text('[aircraft]\nattributes = { payload = "camera" }\n')
    return root, later


_CONTENTS = {
    "log": "SELECT aircraft_id, format, start_utc FROM log ORDER BY 1, 3",
    "run": "SELECT l.aircraft_id, d.loop, d.kind, r.status FROM tuning_run r JOIN dataset d ON r.dataset_id = d.id"
    " JOIN log l ON d.log_id = l.id ORDER BY 1",
    "gain": "SELECT parameter, count(*) FROM gain GROUP BY parameter ORDER BY 1",
    "quarantine": "SELECT path, error FROM quarantine ORDER BY 1",
}


def _contents(settings: Settings) -> dict[str, list[tuple]]:
    with settings.engine().connect() as conn:
        return {name: [tuple(r) for r in conn.execute(sa.text(q))] for name, q in _CONTENTS.items()}


def test_a_backfill_then_a_retune_of_what_arrived(fleet, tmp_path, prefect_harness):
    from flows.backfill_flow import backfill_flow
    from flows.retune_flow import retune_flow

    root, later = fleet
    settings = Settings.resolve(home=str(tmp_path / "home"))
    where = (str(settings.home), str(settings.lake), settings.store_url)
    first = backfill_flow(str(root), *where)
    assert sorted(Path(d["path"]).relative_to(root).as_posix() for d in first["ingested"]) == [
        "alpha/day1/inflight-torque.ulg", "bravo/day1/inflight-torque.ulg", "charlie/day1/inflight-torque.ulg",
        "charlie/header-only.ulg",
    ]  # fmt: skip
    assert [(Path(d["path"]).name, Path(d["same_as"]).name) for d in first["duplicates"]] == [
        ("copy.ulg", "inflight-torque.ulg")
    ]
    stored = _contents(settings)
    assert [(a, f) for a, f, _ in stored["log"]] == [
        (f"uuid-{UUIDS['alpha']}", "ulog"), (f"uuid-{UUIDS['bravo']}", "ulog"), (f"uuid-{UUIDS['charlie']}", "ulog"),
        (f"uuid-{UUIDS['charlie']}", "ulog"),
    ]  # fmt: skip
    assert [str(t)[:19] for _, _, t in stored["log"]] == ["2026-06-01 12:00:00"] * 4  # the header carries it
    assert stored["run"] == [
        (f"uuid-{UUIDS[a]}", "pitch-attitude", "closed-loop-input", "recommended") for a in sorted(UUIDS)
    ]
    assert stored["gain"] == [(p, 3) for p in sorted(PITCH_CASCADE)]  # each run's five, and no more
    assert [(Path(p).name, e.split(": ", 1)[1][:15]) for p, e in stored["quarantine"]] == [
        ("noise.ulg", "not a ULog file")
    ]
    again = backfill_flow(str(root), *where)
    assert again["ingested"] == [] and len(again["skipped"]) == 4 and _contents(settings) == stored

    for name in ("alpha", "charlie"):  # the next day's flights arrive
        shutil.copytree(later / name, root / name, dirs_exist_ok=True)
    gains = next(r["gains"] for r in first["runs"] if r["aircraft"] == f"uuid-{UUIDS['bravo']}")
    start = datetime(2026, 6, 2, 12, tzinfo=UTC)  # and bravo flies its new gains around the field
    write_scenario("pilot-pitch", root / "bravo" / "day2", seed=46, sys_uuid=UUIDS["bravo"], start_utc=start,
                   parameters=gains)  # fmt: skip
    retuned = retune_flow(str(root), *where, threshold=1e-9)
    new = {r["aircraft"]: r for r in retuned["runs"]}
    assert {r["log_id"] for r in retuned["runs"]}.isdisjoint(r["log_id"] for r in first["runs"])  # only what arrived
    assert sorted(new) == [f"uuid-{UUIDS[a]}" for a in sorted(UUIDS)]  # bravo's pilot flight is an experiment too
    bravo_run = next(r["run_id"] for r in first["runs"] if r["aircraft"] == f"uuid-{UUIDS['bravo']}")
    assert [(c["run_id"], c["loop"], c["verdict"]) for c in retuned["checks"]] == [
        (bravo_run, "pitch-rate", "delivered"), (bravo_run, "pitch-attitude", "delivered")
    ]  # fmt: skip
    assert {d["aircraft"] for d in retuned["drift"]} == {f"uuid-{UUIDS['alpha']}"}  # charlie: a new configuration
    # every gain tuned moved by more than 1e-9 (K is held at 1: PX4's parallel form)
    assert {d["parameter"] for d in retuned["drift"]} == set(PITCH_CASCADE) - {"MC_PITCHRATE_K"}
    assert retuned["watermarks"][f"uuid-{UUIDS['alpha']}"] == "2026-06-02T12:00:00+00:00"
    assert len(_contents(settings)["run"]) == 6


def test_a_retune_waits_out_a_failing_prefect_api_at_its_lock_or_tunes_nothing(tmp_path, prefect_harness, monkeypatch):
    """A machine's shared Prefect database busy under a backfill answers 503 (the soak met it): asked again, then
    past the patience every due log is a failure with the reason and nothing moves; the re-run tunes."""
    import httpx
    import prefect.concurrency.sync as sync
    from prefect.concurrency._asyncio import ConcurrencySlotAcquisitionError

    from flows import retune_flow as module

    root = tmp_path / "incoming"
    _flight(root, "alpha", 3, 47)
    settings = Settings.resolve(home=str(tmp_path / "home"))
    where = (str(settings.home), str(settings.lake), settings.store_url)
    real, asked = sync.concurrency, []
    request = httpx.Request("POST", "http://127.0.0.1/api/v2/concurrency_limits/increment-with-lease")
    busy = httpx.HTTPStatusError("busy", request=request, response=httpx.Response(503, request=request))

    def failing(names, *args, busy_for=10**9, **kwargs):
        asked.append(names)
        if len(asked) <= busy_for:
            raise ConcurrencySlotAcquisitionError(f"Unable to acquire concurrency slots on {names!r}") from busy
        return real(names, *args, **kwargs)

    monkeypatch.setattr(sync, "concurrency", failing)
    monkeypatch.setattr(module, "LOCK_PATIENCE", 0.5)
    refused = module.retune_flow(str(root), *where)
    log_id = refused["ingested"][0]["log_id"]
    assert refused["runs"] == [] and refused["drift"] == [] and refused["watermarks"] == {}
    assert [f["log_id"] for f in refused["failed"]] == [log_id]
    assert refused["failed"][0]["reason"] == (
        f"Prefect's API kept failing for 0.5 s while this retune asked for the lock of uuid-{UUIDS['alpha']} "
        "(503 Service Unavailable); run the retune again (a Prefect server, PREFECT_API_URL, holds concurrent fleet "
        "work better than one machine's shared SQLite database)"
    )
    assert _contents(settings)["run"] == []  # nothing half-done: the log is in the store, untuned

    asked.clear()
    monkeypatch.setattr(sync, "concurrency", lambda names, *a, **k: failing(names, *a, busy_for=2, **k))
    monkeypatch.setattr(module, "LOCK_PATIENCE", 30.0)
    retuned = module.retune_flow(str(root), *where)
    assert len(asked) == 3  # two 503s waited out, then the lock
    assert [r["log_id"] for r in retuned["runs"]] == [log_id] and retuned["failed"] == []
    assert retuned["watermarks"] == {f"uuid-{UUIDS['alpha']}": "2026-06-03T12:00:00+00:00"}
