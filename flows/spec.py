"""The spec file (ARCHITECTURE.md): what each experiment in a log was and how to tune it, found and validated.

A spec is TOML: ``[[experiment]]`` tables (loop, kind, window, sample time, source, and
``[experiment.tuning]``), ``[aircraft]`` attributes, ``[[mocap]]`` pairing keys and ``[drift]``.
It is looked up as ``--spec FILE``, else ``<log stem>.ddtune.toml`` beside the log, else the
nearest ``ddtune.toml`` in the log's folder or above. Every problem is reported with its key path
(``experiment[0].tuning.inner.reference.wn: must be > 0``), all of them at once.
"""

from __future__ import annotations

import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ingest.datasets import ExperimentKind
from tuning.loops import LOOP_PAIRS, TUNED

__all__ = [
    "DRIFT_THRESHOLD",
    "KINDS",
    "LOOPS",
    "ExperimentSpec",
    "LoopTuning",
    "MocapSpec",
    "Reference",
    "Spec",
    "SpecError",
    "TuningSpec",
    "Weight",
    "experiment_from_dict",
    "find_spec",
    "load_spec",
    "parse_spec",
]

LOOPS = TUNED  # the loop pairs ddtune tunes (tuning.loops owns the table)
DRIFT_THRESHOLD = 0.25  # a gain that moved by more than a quarter since its last recommended tuning is flagged
KINDS = tuple(kind.value for kind in ExperimentKind)  # the spec's `kind` values
METHODS = ("vrft", "cbt")
INSTRUMENTS = ("none", "arx", "oe", "closed-loop")


class SpecError(ValueError):
    """A spec file that cannot be used; ``problems`` lists each with its key path."""

    def __init__(self, source: str, problems: list[str]) -> None:
        self.problems = problems
        super().__init__(f"{source}: " + "; ".join(problems))


@dataclass(frozen=True)
class Reference:
    """A second-order reference model: ω_n [rad/s] (or ``"auto"``: the certified-bandwidth search), ζ,
    delay [s], an extra pole and zero [rad/s]; ``bounds`` [rad/s] limit the search."""

    wn: float | str
    zeta: float
    delay: float | None = None  # None: from the data (the plant's input delay)
    pole: float | None = None
    zero: float | None = None
    bounds: tuple[float, float] | None = None


@dataclass(frozen=True)
class Weight:
    """A Butterworth weighting filter W(z) of the model-matching criterion."""

    butterworth_order: int
    cutoff: float  # rad/s


@dataclass(frozen=True)
class LoopTuning:
    reference: Reference | None = None  # None: the documented automatic model
    weight: Weight | None = None


@dataclass(frozen=True)
class TuningSpec:
    method: str = "vrft"
    structure: str = "px4"
    feedforward: bool = False
    instrument: str | None = None  # None: oe for open-loop data, closed-loop otherwise
    oe: tuple[int, int] = (5, 5)
    arx: tuple[int, int] = (5, 5)
    certify: bool = True
    inner: LoopTuning = field(default_factory=LoopTuning)
    outer: LoopTuning = field(default_factory=LoopTuning)
    refine: bool = True  # VRFT's gains moved to the least J_MR on the data's plant model (tuning.refine)


@dataclass(frozen=True)
class ExperimentSpec:
    loop: str
    kind: str | None = None  # None: found from the log
    window: tuple[float, float] | None = None  # None: automatic detection
    sample_time: float | None = None
    source: str = "px4"
    tuning: TuningSpec = field(default_factory=TuningSpec)


@dataclass(frozen=True)
class MocapSpec:
    file: str | None = None  # None: a .mcap/.csv with the flight log's stem beside it
    body: str | None = None
    units: str | None = None
    up: str | None = None


@dataclass(frozen=True)
class Spec:
    """A validated spec; ``path`` is where it came from (None: built in code or automatic)."""

    experiments: tuple[ExperimentSpec, ...] = ()
    attributes: dict[str, object] = field(default_factory=dict)
    mocap: tuple[MocapSpec, ...] = ()
    drift_threshold: float = DRIFT_THRESHOLD
    path: Path | None = None
    aircraft_name: str | None = None  # [aircraft] name: the store's name for the aircraft (it may change)

    def as_dict(self) -> dict:
        """The spec as plain data (what the store keeps with each run)."""
        out = asdict(self)
        out.pop("path")
        return out

    @property
    def digest(self) -> str:
        """sha256 of the spec's canonical JSON: part of a run's identity."""
        from store.writes import canonical_digest

        return canonical_digest(self.as_dict())


def experiment_from_dict(d: dict) -> ExperimentSpec:
    """An :class:`ExperimentSpec` back from ``dataclasses.asdict`` (after a JSON round trip: tuples as lists).

    Examples
    --------
    >>> import json
    >>> from dataclasses import asdict
    >>> from flows.spec import ExperimentSpec, experiment_from_dict
    >>> e = ExperimentSpec("pitch-attitude", "open-loop", window=(1.0, 9.0))
    >>> experiment_from_dict(json.loads(json.dumps(asdict(e)))) == e
    True
    """
    t = dict(d["tuning"])
    for name in ("inner", "outer"):
        ref, weight = t[name].get("reference"), t[name].get("weight")
        if ref and ref.get("bounds"):
            ref = {**ref, "bounds": tuple(ref["bounds"])}
        t[name] = LoopTuning(Reference(**ref) if ref else None, Weight(**weight) if weight else None)
    t["oe"], t["arx"] = tuple(t["oe"]), tuple(t["arx"])
    window = tuple(d["window"]) if d.get("window") else None
    return ExperimentSpec(d["loop"], d["kind"], window, d["sample_time"], d["source"], TuningSpec(**t))


def find_spec(log: str | Path, explicit: str | Path | None = None) -> Path | None:
    """The spec file for a log: ``explicit``, ``<stem>.ddtune.toml`` beside it, or the nearest ``ddtune.toml``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from flows.spec import find_spec
    >>> root = pathlib.Path(tempfile.mkdtemp())
    >>> (root / "day1").mkdir()
    >>> _ = (root / "ddtune.toml").write_text("")
    >>> find_spec(root / "day1" / "f.ulg") == root / "ddtune.toml"
    True
    >>> _ = (root / "day1" / "f.ddtune.toml").write_text("")
    >>> find_spec(root / "day1" / "f.ulg").name
    'f.ddtune.toml'
    """
    if explicit is not None:
        return Path(explicit)
    log = Path(log).resolve()
    beside = log.with_name(f"{log.stem}.ddtune.toml")
    if beside.is_file():
        return beside
    for folder in log.parents:
        candidate = folder / "ddtune.toml"
        if candidate.is_file():
            return candidate
    return None


def load_spec(path: str | Path) -> Spec:
    """Read and validate a spec file; SpecError names the file and every problem's key path."""
    p = Path(path)
    try:
        document = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SpecError(str(p), ["no such file"]) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SpecError(str(p), [f"not valid TOML ({exc})"]) from None
    return parse_spec(document, source=str(p), path=p)


def parse_spec(document: dict, *, source: str = "spec", path: Path | None = None) -> Spec:
    """Validate a parsed TOML document into a :class:`Spec`.

    Examples
    --------
    >>> from flows.spec import parse_spec, SpecError
    >>> s = parse_spec({"experiment": [{"loop": "pitch-attitude", "kind": "open-loop"}]})
    >>> s.experiments[0].tuning.instrument is None, s.experiments[0].window is None
    (True, True)
    >>> try:
    ...     parse_spec({"experiment": [{"loop": "pitch", "tuning": {"inner": {"reference": {"wn": -1}}}}]})
    ... except SpecError as exc:
    ...     print(exc.problems)
    ["experiment[0].loop: 'pitch' is not one of roll-attitude, pitch-attitude, yaw-attitude, x-position, \
y-position", 'experiment[0].tuning.inner.reference.wn: must be > 0 (rad/s) or "auto"', \
'experiment[0].tuning.inner.reference.zeta: missing']
    """
    v = _Validator()
    v.keys(document, "", {"experiment", "aircraft", "mocap", "drift"})
    experiments = tuple(
        e for i, raw in enumerate(v.list_of_tables(document, "experiment")) if (e := _experiment(v, raw, i))
    )
    aircraft = v.table(document, "aircraft")
    v.keys(aircraft, "aircraft", {"attributes", "name"})
    attributes = v.table(aircraft, "attributes", "aircraft")
    name = aircraft.get("name")
    if name is not None and not (isinstance(name, str) and 0 < len(name) <= 200):
        v.problem("aircraft.name", "must be a string of 1 to 200 characters")
        name = None
    for key, value in attributes.items():
        if not isinstance(value, str | int | float | bool):
            v.problem(f"aircraft.attributes.{key}", "must be a string, number or boolean")
    mocap = tuple(_mocap(v, raw, i) for i, raw in enumerate(v.list_of_tables(document, "mocap")))
    drift = v.table(document, "drift")
    v.keys(drift, "drift", {"threshold"})
    threshold = v.number(drift, "threshold", "drift", default=DRIFT_THRESHOLD, low=0.0)
    if v.problems:
        raise SpecError(source, v.problems)
    return Spec(experiments, dict(attributes), mocap, float(threshold), path, name)


def _experiment(v: _Validator, raw: dict, i: int) -> ExperimentSpec | None:
    at = f"experiment[{i}]"
    v.keys(raw, at, {"loop", "kind", "window", "sample_time", "source", "tuning"})
    named = LOOP_PAIRS.get(raw.get("loop")) if isinstance(raw.get("loop"), str) else None
    if named is not None and not named.tuned:
        v.problem(f"{at}.loop", f"{named.name!r}: {named.not_tuned}; tune one of {', '.join(LOOPS)}")
        loop = None
    else:
        loop = v.choice(raw, "loop", at, LOOPS, required=True)
    kind = v.choice(raw, "kind", at, KINDS)
    window = None
    if "window" in raw:
        w = raw["window"]
        if not (isinstance(w, list) and len(w) == 2 and all(_is_number(x) for x in w)) or not w[1] > w[0] >= 0:
            v.problem(f"{at}.window", "must be [start, end] in seconds with 0 <= start < end")
        else:
            window = (float(w[0]), float(w[1]))
    sample_time = v.number(raw, "sample_time", at, low=0.0, strict=True)
    source = v.choice(raw, "source", at, ("px4", "mocap"), default="px4")
    if source == "mocap" and loop is not None and not loop.endswith("-position"):
        v.problem(f"{at}.source", "'mocap' is for position loops")
    tuning = _tuning(v, v.table(raw, "tuning", at), f"{at}.tuning")
    if loop is None:
        return None
    return ExperimentSpec(loop, kind, window, sample_time, source or "px4", tuning)


def _tuning(v: _Validator, raw: dict, at: str) -> TuningSpec:
    known = {"method", "structure", "feedforward", "instrument", "oe", "arx", "certify", "refine", "inner", "outer"}
    v.keys(raw, at, known)
    method = v.choice(raw, "method", at, METHODS, default="vrft")
    structure = v.choice(raw, "structure", at, ("px4", "pid"), default="px4")
    feedforward = v.boolean(raw, "feedforward", at, default=False)
    instrument = v.choice(raw, "instrument", at, INSTRUMENTS)
    oe = _orders(v, raw, "oe", at, ("nb", "nf"))
    arx = _orders(v, raw, "arx", at, ("na", "nb"))
    certify = v.boolean(raw, "certify", at, default=True)
    refine = v.boolean(raw, "refine", at, default=True)
    loops = {}
    for name in ("inner", "outer"):
        table = v.table(raw, name, at)
        v.keys(table, f"{at}.{name}", {"reference", "weight"})
        loops[name] = LoopTuning(_reference(v, table, f"{at}.{name}"), _weight(v, table, f"{at}.{name}"))
    return TuningSpec(
        method or "vrft",
        structure or "px4",
        bool(feedforward),
        instrument,
        oe,
        arx,
        bool(certify),
        **loops,
        refine=bool(refine),
    )


def _orders(v: _Validator, raw: dict, key: str, at: str, names: tuple[str, str]) -> tuple[int, int]:
    table = v.table(raw, key, at)
    v.keys(table, f"{at}.{key}", set(names))
    out = []
    for n in names:
        value = table.get(n, 5)
        if not (isinstance(value, int) and not isinstance(value, bool) and 1 <= value <= 20):
            v.problem(f"{at}.{key}.{n}", "must be a whole number from 1 to 20")
            value = 5
        out.append(int(value))
    return out[0], out[1]


def _reference(v: _Validator, parent: dict, at: str) -> Reference | None:
    if "reference" not in parent:
        return None
    raw = v.table(parent, "reference", at)
    at = f"{at}.reference"
    v.keys(raw, at, {"wn", "zeta", "delay", "pole", "zero", "bounds"})
    wn = raw.get("wn")
    if wn is None:
        v.problem(f"{at}.wn", "missing")
    elif not (wn == "auto" or (_is_number(wn) and wn > 0)):
        v.problem(f"{at}.wn", 'must be > 0 (rad/s) or "auto"')
        wn = None
    zeta = v.number(raw, "zeta", at, required=True, low=0.0, strict=True)
    delay = v.number(raw, "delay", at, low=0.0)
    pole = v.number(raw, "pole", at, low=0.0, strict=True)
    zero = v.number(raw, "zero", at, low=0.0, strict=True)
    bounds = None
    if "bounds" in raw:
        b = raw["bounds"]
        if not (isinstance(b, list) and len(b) == 2 and all(_is_number(x) for x in b)) or not 0 < b[0] < b[1]:
            v.problem(f"{at}.bounds", "must be [low, high] in rad/s with 0 < low < high")
        else:
            bounds = (float(b[0]), float(b[1]))
    if wn is None or zeta is None:
        return None
    return Reference(wn if wn == "auto" else float(wn), float(zeta), delay, pole, zero, bounds)


def _weight(v: _Validator, parent: dict, at: str) -> Weight | None:
    if "weight" not in parent:
        return None
    raw = v.table(parent, "weight", at)
    at = f"{at}.weight"
    v.keys(raw, at, {"butterworth_order", "cutoff"})
    order = raw.get("butterworth_order")
    if not (isinstance(order, int) and not isinstance(order, bool) and 1 <= order <= 12):
        v.problem(f"{at}.butterworth_order", "must be a whole number from 1 to 12")
        order = None
    cutoff = v.number(raw, "cutoff", at, required=True, low=0.0, strict=True)
    return Weight(order, float(cutoff)) if order is not None and cutoff is not None else None


def _mocap(v: _Validator, raw: dict, i: int) -> MocapSpec:
    at = f"mocap[{i}]"
    v.keys(raw, at, {"file", "body", "units", "up"})
    text = {}
    for key in ("file", "body"):
        value = raw.get(key)
        if value is not None and not isinstance(value, str):
            v.problem(f"{at}.{key}", "must be a string")
            value = None
        text[key] = value
    return MocapSpec(
        text["file"], text["body"], v.choice(raw, "units", at, ("m", "mm")), v.choice(raw, "up", at, ("z", "y"))
    )


def _is_number(x: object) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


class _Validator:
    """Collects problems with their key paths instead of stopping at the first."""

    def __init__(self) -> None:
        self.problems: list[str] = []

    def problem(self, key: str, text: str) -> None:
        self.problems.append(f"{key}: {text}")

    def keys(self, table: dict, at: str, allowed: set[str]) -> None:
        for key in sorted(set(table) - allowed):
            self.problem(f"{at}.{key}" if at else key, f"unknown key (expected one of {', '.join(sorted(allowed))})")

    def table(self, parent: dict, key: str, at: str = "") -> dict:
        value = parent.get(key, {})
        if not isinstance(value, dict):
            self.problem(f"{at}.{key}" if at else key, "must be a table")
            return {}
        return value

    def list_of_tables(self, parent: dict, key: str) -> list[dict]:
        value = parent.get(key, [])
        if not isinstance(value, list) or not all(isinstance(x, dict) for x in value):
            self.problem(key, f"must be an array of tables ([[{key}]])")
            return []
        return value

    def choice(self, table: dict, key: str, at: str, options, *, required: bool = False, default=None):
        if key not in table:
            if required:
                self.problem(f"{at}.{key}", "missing")
            return default
        value = table[key]
        if value not in options:
            self.problem(f"{at}.{key}", f"{value!r} is not one of {', '.join(options)}")
            return default
        return value

    def boolean(self, table: dict, key: str, at: str, *, default: bool) -> bool:
        value = table.get(key, default)
        if not isinstance(value, bool):
            self.problem(f"{at}.{key}", "must be true or false")
            return default
        return value

    def number(
        self, table: dict, key: str, at: str, *, required=False, default=None, low=None, strict=False
    ) -> float | None:
        if key not in table:
            if required:
                self.problem(f"{at}.{key}", "missing")
            return default
        value = table[key]
        if not _is_number(value):
            self.problem(f"{at}.{key}", "must be a number")
            return default
        if low is not None and (value <= low if strict else value < low):
            self.problem(f"{at}.{key}", f"must be {'>' if strict else '>='} {low:g}")
            return default
        return float(value)
