"""The simulator: synthetic logs of an arm hit by known point forces, with their truth.

Needs the optional extra `sim` (Pinocchio). `simulate` runs a named scenario (`SCENARIOS`);
`write_simulation` writes the log, `<stem>.truth.csv` and `<stem>.toml`.
"""

from __future__ import annotations

from .scenarios import SCENARIOS, T0_NS, Scenario, build_scenario
from .simulate import (
    TRUTH_EXTRA_COLUMNS,
    Simulation,
    TruthEvent,
    companion_paths,
    run_scenario,
    simulate,
    truth_csv_text,
    write_simulation,
)

__all__ = [
    "SCENARIOS",
    "T0_NS",
    "TRUTH_EXTRA_COLUMNS",
    "Scenario",
    "Simulation",
    "TruthEvent",
    "build_scenario",
    "companion_paths",
    "run_scenario",
    "simulate",
    "truth_csv_text",
    "write_simulation",
]
