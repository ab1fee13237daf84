# The whole swarm on a host with a container engine (DESIGN.md section 2). Without one,
# `swarm up` (the native launcher) starts the same processes with the same commands;
# tests/test_compose.py checks this file against the Compose Specification and each command
# against the `swarm` CLI, tests/test_containers.py runs it with Podman.
#
# Access control is on. The credentials are made once, on the host, with the agents'
# services beside them (one service per agent, each with its own credential):
#
#   swarm image build                                    # the images (no registry needed)
#   swarm credentials make credentials --agents 20 --compose compose.agents.yaml
#   docker compose -f compose.yaml -f compose.agents.yaml up       # the demo, 20 agents
#   # without a registry (eclipse/zenoh cannot be pulled): add -f compose.no-registry.yaml
#   SCENARIO=fig4_32_pitchfork AGENTS=12 docker compose -f compose.yaml \
#       -f compose.agents.yaml up router viewer world agent-0 ... agent-11
#   docker compose run --rm gs                           # the console, attached
#   http://localhost:9090                                # the rerun web viewer
#
# Each service is given its own secret only (compose secrets, from ${CREDENTIALS}, default
# ./credentials): the router the users dictionary and its configuration (zenohd.json5, the
# access-control list inside), the world and the console theirs, agent K agent-K.
#
# Past one host: on host A, `AGENTS=20 docker compose up router viewer world`; on host B,
# with the credentials folder holding only its agents' files, `ROUTER=tcp/HOST_A:7447
# docker compose -f compose.yaml -f compose.agents.yaml up --no-deps agent-0 ... agent-9`:
# the world waits for its 20 agents to join, from wherever they run.

name: bifurcating-swarm

x-swarm: &swarm
  build: .
  image: bifurcating-swarm:latest
  restart: "no"

services:
  router:
    # the official router, zenohd, of the zenoh release the project pins (eclipse-zenoh
    # 1.10), from the configuration swarm credentials make --compose wrote: where no
    # registry is reachable, compose.no-registry.yaml runs `swarm router` from the same file
    image: docker.io/eclipse/zenoh:1.10.2
    restart: "no"
    init: true  # as zenoh's docs run it (docker run --init): signals reach the router
    command: ["--config", "/run/secrets/zenohd.json5"]
    secrets:
      - users
      - source: zenohd
        target: zenohd.json5
    ports:
      - "7447:7447"

  viewer:
    <<: *swarm
    # rerun's own server: gRPC for the world's telemetry, the web viewer over HTTP; every
    # address inside its container, this host's 127.0.0.1 only outside it
    command: ["rerun", "--serve-web", "--bind", "0.0.0.0", "--web-viewer-port", "9090",
              "--port", "9876"]
    ports:
      - "127.0.0.1:9090:9090"
      - "127.0.0.1:9876:9876"

  world:
    <<: *swarm
    command: ["swarm", "world", "${SCENARIO:-demo}",
              "--set", "agents.n=${AGENTS:-20}",
              "--connect", "${ROUTER:-tcp/router:7447}", "--auth", "/run/secrets/world",
              "--record", "/runs/flight.rec", "--json-out", "/runs/result.json",
              "--rerun", "connect=rerun+http://viewer:9876/proxy"]
    secrets: [world]
    volumes:
      - runs:/runs
    # a realtime world runs its clock at SCHED_FIFO where permitted (--rt-priority); without
    # this it runs on at an ordinary priority and its log says so
    cap_add:
      - SYS_NICE
    depends_on:
      - router
      - viewer

  gs:
    <<: *swarm
    command: ["swarm", "gs", "--connect", "${ROUTER:-tcp/router:7447}",
              "--auth", "/run/secrets/gs"]
    secrets: [gs]
    stdin_open: true
    tty: true
    profiles: ["console"]
    depends_on:
      - world

secrets:
  users:
    file: ${CREDENTIALS:-./credentials}/users
  zenohd:
    file: ${CREDENTIALS:-./credentials}/zenohd.json5
  world:
    file: ${CREDENTIALS:-./credentials}/world
  gs:
    file: ${CREDENTIALS:-./credentials}/gs

volumes:
  runs:
