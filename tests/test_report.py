"""`ddtune report` through the installed command: a run's page and the fleet's, self-contained, saying why."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from conftest import ddtune

from simulate.logs import write_scenario

UUID = "e5" * 12


@pytest.fixture(scope="module")
def home(tmp_path_factory) -> tuple[Path, dict]:
    """A home with a recommended run and one slower than what flies (a spec's slow reference model,
    ω_n 16 rad/s: "keep current")."""
    root = tmp_path_factory.mktemp("report")
    home = root / "home"
    write_scenario("inflight-torque", root / "ok", seed=61, duration=30.0, sys_uuid=UUID)
    write_scenario("inflight-torque", root / "slow", seed=62, duration=30.0, sys_uuid=UUID)
    spec = root / "slow.toml"
    spec.write_text(
        '[[experiment]]\nloop = "pitch-attitude"\nkind = "closed-loop-input"\n[experiment.tuning]\n'
        "inner.reference = { wn = 16.0, zeta = 0.7 }\n",
        encoding="utf-8",
    )
    first = json.loads(ddtune("tune", root / "ok", "--json", home=home).stdout)["runs"]
    second = json.loads(ddtune("tune", root / "slow", "--spec", spec, "--json", home=home).stdout)["runs"]
    runs = {r["status"]: r for r in first + second}
    assert "recommended" in runs and "keep current" in runs, runs
    return home, runs


def _report(home: Path, *args: str) -> str:
    out_file = home.parent / "out.html"
    out = ddtune("report", *args, "--out", out_file, home=home)
    assert out.returncode == 0 and out.stdout.strip() == f"wrote {out_file}", out.stderr
    return out_file.read_text()


def _text(page: str) -> str:
    return re.sub(r"\s+", " ", re.sub(r"<[^>]+>", " ", re.sub(r"<(svg|style).*?</\1>", " ", page, flags=re.S)))


@pytest.mark.slow
def test_a_recommended_runs_report_has_every_figure_and_no_network(home):
    page = _report(home[0], str(home[1]["recommended"]["run_id"]))
    text = _text(page)
    for heading in ("Summary", "Experiment", "Inner loop: reference model and tuned loop", "Outer loop: reference "
                    "model and tuned loop", "Closed-loop poles", "Certificate, inner loop", "Gains"):  # fmt: skip
        assert heading in text, heading
    assert page.count("<svg") >= 8  # time histories, Bode and step per loop, poles, two certificates, search
    assert not re.search(r"(src|href)=['\"]?https?:", page)  # self-contained
    gains = home[1]["recommended"]["gains"]
    assert f"MC_PITCHRATE_P pitch-rate 0.06 {gains['MC_PITCHRATE_P']:.4g}" in text  # in the log, tuned, change
    assert "every pole inside the unit circle" in text


@pytest.mark.slow
def test_a_run_the_data_cannot_certify_shows_why_where_a_user_looks(home):
    other = next(r for s, r in home[1].items() if s != "recommended")
    text = _text(_report(home[0], str(other["run_id"])))
    assert other["status"] in text and "what to do next:" in text
    assert "binding at" in _report(home[0], str(other["run_id"]))  # |Δ| against the threshold, the binding frequency
    assert "excited band" in text


@pytest.mark.slow
def test_the_fleet_page_lists_the_aircraft_and_its_gains(home):
    text = _text(_report(home[0], "--fleet"))
    assert f"Aircraft uuid-{UUID}" in text and "MC_PITCHRATE_P" in text and "1 aircraft, 1 recommended runs" in text


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ((), "give a RUN_ID (see ddtune runs) or --fleet"),
        (("1", "--fleet"), "give a RUN_ID (see ddtune runs) or --fleet"),
        (("99",), "no tuning run 99 in the store"),
        (("1", "--aircraft", "x"), "--aircraft goes with --fleet"),
    ],
)
def test_a_report_asked_for_wrongly_is_one_line(home, args, message):
    out = ddtune("report", *args, "--out", home[0].parent / "bad.html", home=home[0])
    assert out.returncode == 2 and message in out.stderr and "Traceback" not in out.stderr, out.stderr
    assert not (home[0].parent / "bad.html").exists()


def _browser() -> str:
    """Headless Chromium (Debian's ``chromium``; ``.ci/run`` installs it): skipped without it, failed in CI."""
    import os
    import shutil

    found = shutil.which("chromium") or shutil.which("chromium-browser")
    if found is None:
        if os.environ.get("DDTUNE_REQUIRE_BROWSER") == "1":
            pytest.fail("headless Chromium is required (DDTUNE_REQUIRE_BROWSER=1) but not installed")
        pytest.skip("no chromium on this machine")
    return found


@pytest.mark.browser
def test_both_pages_open_in_a_real_browser_with_every_figure_drawn(home, tmp_path):
    import subprocess

    from matplotlib.image import imread

    browser = _browser()
    for args in ((str(home[1]["recommended"]["run_id"]),), ("--fleet",)):
        page = _report(home[0], *args)
        path = tmp_path / "page.html"
        path.write_text(page)
        flags = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--enable-logging=stderr"]
        dom = subprocess.run([*flags, "--dump-dom", path.as_uri()], capture_output=True, text=True, timeout=120)
        assert dom.returncode == 0 and dom.stdout.count("<svg") == page.count("<svg") > 0, dom.stderr[-2000:]
        assert "CONSOLE" not in dom.stderr and "Uncaught" not in dom.stderr  # no script or console errors
        shot = tmp_path / "shot.png"
        drawn = subprocess.run([*flags, f"--screenshot={shot}", "--window-size=1000,2000", path.as_uri()],
                               capture_output=True, text=True, timeout=120)  # fmt: skip
        assert drawn.returncode == 0 and shot.is_file(), drawn.stderr[-2000:]
        pixels = imread(shot)[..., :3]
        assert pixels.std() > 0.05 and len({tuple(p) for p in pixels[::25, ::25].reshape(-1, 3)}) > 20  # not blank
