"""The ground station (console, missions, MAVLink, telemetry): built in a later issue."""
