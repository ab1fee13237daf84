"""The ground station: the operator's side of a running swarm.

:mod:`ground_station.core` is pure (the console's command language, the pre-flight checks
of the thesis's guarantees, missions); :mod:`ground_station.station` sends verified orders
on the bus and tracks their delivery; :mod:`ground_station.console` is the interactive
console (``swarm gs``); :mod:`ground_station.bridge` relays the UAVs' MAVLink 2 to UDP for
ground-control programs.
"""
