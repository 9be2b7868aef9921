"""`cs paper`: reproduce the paper's experiments 1 and 2 (tables, plots, report), both solvers."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .options import value_not_option


def paper(
    out_dir: Annotated[
        Path,
        typer.Option(
            "--out-dir",
            "-d",
            callback=value_not_option,
            help="Folder for experiment1.csv, experiment2.csv, "
            "figure8.png, figure9.png and report.md (a missing folder is created).",
        ),
    ] = Path("paper_out"),
    noise_force: Annotated[
        float, typer.Option("--noise-force", min=0.0, help="Sensor force noise σ_f per axis, N.")
    ] = 0.05,
    noise_torque: Annotated[
        float,
        typer.Option("--noise-torque", min=0.0, help="Sensor torque noise σ_τ per axis, N m."),
    ] = 0.002,
    noise_joint: Annotated[
        float,
        typer.Option(
            "--noise-joint",
            min=0.0,
            help="Joint torque noise σ_q per joint (current-mutation constraint), N m.",
        ),
    ] = 0.05,
    seed: Annotated[
        int, typer.Option("--seed", help="Seed of the noise and force directions.")
    ] = 0,
    samples: Annotated[
        int, typer.Option("--samples", min=1, help="Noisy single-sample trials per table row.")
    ] = 200,
) -> None:
    """Reproduce the paper's experiments 1 and 2 on the built-in paper arm, both solvers."""
    from ..app.paper import run_paper, write_paper
    from ..app.process import ensure_folders

    res = run_paper(
        noise_force_n=noise_force,
        noise_torque_nm=noise_torque,
        seed=seed,
        samples=samples,
        noise_joint_nm=noise_joint,
    )
    for note in ensure_folders(dirs=[out_dir]):
        typer.echo(f"note: {note}")
    for path in write_paper(res, out_dir):
        typer.echo(f"wrote {path}")
