# Where the official router image (docker.io/eclipse/zenoh) cannot be pulled, as on a
# machine without a registry: the router is `swarm router` from the project's image (swarm
# image build), run from the same configuration file as zenohd (compose.yaml's command,
# --config /run/secrets/zenohd.json5). With the agents' file:
#
#   docker compose -f compose.yaml -f compose.no-registry.yaml -f compose.agents.yaml up
#
# tests/test_containers.py runs the swarm this way with Podman.

services:
  router:
    image: bifurcating-swarm:latest
    entrypoint: ["swarm", "router"]
