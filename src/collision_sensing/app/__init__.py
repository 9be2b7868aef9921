"""The application layer: one log through the tool, batches, calibration, the paper's experiments,
evaluation, plots and the settings file. It uses core and io and never imports typer or rich; the
CLI (collision_sensing.cli) is its thin skin."""
