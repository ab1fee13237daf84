"""The control law, pure: numpy arrays in, arrays out, SI units, time passed in.

Never imports the bus, telemetry or MAVLink, never reads a clock (an import-linter
contract in pyproject.toml holds the first line).
"""
