"""The demo's small fleet: which flights each aircraft flew, on which day, and the spec files beside them."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

__all__ = ["DEMO_FLEET", "DemoFlight", "write_specs"]


@dataclass(frozen=True)
class DemoFlight:
    """One simulated flight of the demo: aircraft, day, scenario (``simulate.scenarios``: PX4's, ArduCopter's), seed."""

    aircraft: str
    sys_uuid: str
    day: str  # ISO date; the log's UTC start is noon that day
    scenario: str
    seed: int
    payload: str = "none"
    options: tuple[tuple[str, float], ...] = ()  # simulate_flight's options (gyro noise, lead)

    def folder(self, root: Path) -> Path:
        return root / "flights" / self.aircraft / self.day


# Four aircraft: a test-bed rig (open loop), a quad that flies an input-excited pitch experiment on
# two days and carries a camera on the second (a new configuration), one that ran PX4's autotuner
# and a mocap-tracked position experiment, and an ArduCopter that flew SYSTEMID.
DEMO_FLEET: tuple[DemoFlight, ...] = (
    # the rig's log is experiment from its first sample (no rest before the PRBS), gyro noise 0.01 rad/s:
    # as hard as the held-out test-bed logs of the thesis's plant
    DemoFlight(
        "alpha",
        "00000000000000000a1fa001",
        "2026-06-01",
        "testbed-open-loop",
        11,
        options=(("lead", 0.0), ("gyro_noise", 0.01)),
    ),
    DemoFlight("bravo", "00000000000000000b7a0002", "2026-06-01", "inflight-torque", 12),
    DemoFlight("bravo", "00000000000000000b7a0002", "2026-06-02", "inflight-torque", 13, payload="camera"),
    DemoFlight("charlie", "000000000000000000c4a003", "2026-06-01", "inflight-rate-setpoint", 14),
    DemoFlight("charlie", "000000000000000000c4a003", "2026-06-02", "position-open-loop", 15),
    # an ArduCopter (its board's UID as the id) that flew SYSTEMID with the chirp at the pitch mixer
    DemoFlight("delta", "00000000000000000de1a004", "2026-06-01", "systemid-mixer", 16, options=(("SID_T_REC", 40.0),)),
)


def write_specs(root: Path, fleet: tuple[DemoFlight, ...] = DEMO_FLEET) -> list[Path]:
    """A ``ddtune.toml`` in each flight's folder: the aircraft's name and payload (its configuration)."""
    written = []
    for f in fleet:
        folder = f.folder(root)
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / "ddtune.toml"
        text = f'[aircraft]\nname = "{f.aircraft}"\nattributes = {{ payload = "{f.payload}" }}\n'
        if f.scenario == "position-open-loop":
            text += '\n[[experiment]]\nloop = "x-position"\nsource = "mocap"\n\n[[mocap]]\nunits = "m"\n'
        path.write_text(text, encoding="utf-8")
        written.append(path)
    return written
