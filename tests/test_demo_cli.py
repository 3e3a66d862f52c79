"""The main job as a new user meets it: ``ddtune demo``'s whole output, and Ctrl-C at two points of it.

(Its own file, so that pytest-xdist's ``--dist loadfile`` runs these two minutes beside the rest.)
"""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import INTERRUPTED, ddtune, interrupt_ddtune

pytestmark = pytest.mark.slow  # end to end: the full suite only (README's test command)


# inside Prefect's import; mid-flow with its API running (the whole demo takes ≈ 20 s on a quiet machine)
@pytest.mark.parametrize("after", [3.0, 11.0])
def test_ctrl_c_stops_the_demo_within_two_seconds_and_leaves_no_process(tmp_path, after):
    rc, out, err, took = interrupt_ddtune(["demo"], tmp_path / "home", after)
    if rc == 0:
        pytest.skip(f"ddtune demo finished within {after} s")
    assert rc == 130 and took < 2.0, (rc, took, err[-2000:])
    assert err.strip() == f"ddtune demo: {INTERRUPTED}", err[-2000:]
    assert "Traceback" not in out + err and "EventsWorker" not in err


def test_the_demo_ends_clean_and_every_line_of_its_output_is_ddtunes(tmp_path):
    out = ddtune("demo", "--out", tmp_path / "demo", home=tmp_path / "home")
    assert out.returncode == 0 and out.stderr == "", out.stderr[-3000:]
    lines = out.stdout.splitlines()
    assert lines[0].split()[:4] == ["run", "aircraft", "loop", "pair"] and set(lines[1]) == {"-"}
    rows = [line for line in lines[2:] if line[:4].strip().isdigit()]
    assert len(rows) == 6 and all(" recommended " in r for r in rows)
    assert sum(" ATC_RAT_PIT_P " in r for r in rows) == 1  # the ArduCopter, with ArduPilot's names
    legend = lines.index(next(line for line in lines if line.startswith("margin:")))
    assert lines[legend - 1] == "" and "cost J_i" in lines[legend] and "ω_n i/o" in lines[legend]
    assert lines[legend + 1 :][:2] == ["", "parameter files (ddtune export RUN --out FILE):"]
    params = lines[legend + 3 : legend + 9]
    assert len(params) == 6 and all(p.startswith("  run ") for p in params)
    assert sorted(p.rsplit(".", 1)[1] for p in params) == ["params"] * 5 + ["parm"]
    assert all(Path(p.split(": ", 1)[1]).is_file() for p in params)
    assert lines[legend + 9] == "" and lines[legend + 10].startswith("reports (ddtune report RUN --out FILE): ")
    assert len(lines) == legend + 11
    reports = sorted((tmp_path / "demo" / "reports").iterdir())
    assert [p.name for p in reports] == ["fleet.html"] + [f"run-{k}.html" for k in range(1, 7)]
    for page in reports:  # open-loop, closed-loop, autotune-style and position runs, and the fleet: all drawn
        figures = _figures(page.read_text())
        assert figures and all(f["drawn"] for f in figures), page.name


def _figures(page: str) -> list[dict]:
    """Every <svg> of a page (parsed as HTML), with whether it draws anything (paths or embedded images)."""
    from html.parser import HTMLParser

    class Figures(HTMLParser):
        def __init__(self) -> None:
            super().__init__()
            self.found: list[dict] = []
            self.depth = 0

        def handle_starttag(self, tag, attrs) -> None:
            if tag == "svg":
                self.depth += 1
                if self.depth == 1:
                    self.found.append({"drawn": False})
            elif self.depth and tag in ("path", "image", "use"):
                self.found[-1]["drawn"] = True

        def handle_endtag(self, tag) -> None:
            if tag == "svg":
                self.depth -= 1

    parser = Figures()
    parser.feed(page)
    parser.close()
    return parser.found
