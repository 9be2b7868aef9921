"""Pure computation on numpy arrays: models, kinematics, compensation, surfaces, localisation, detection.

Nothing here knows that files exist: no imports of collision_sensing.io, .cli, typer, rich or matplotlib.
"""
