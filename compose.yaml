# The whole swarm on a host with a container engine (DESIGN.md section 2): `docker compose
# up`. Without one, `swarm up` (the native launcher) starts the same processes with the
# same commands; tests/test_compose.py checks this file against the Compose Specification
# and each command against the `swarm` CLI.
#
#   docker compose up                       the demo (20 agents), as `swarm up` runs it
#   SCENARIO=fig4_32_pitchfork AGENTS=12 IDS=0-11 docker compose up
#   docker compose run --rm gs              the console, attached to the terminal
#   http://localhost:9090                   the rerun web viewer
#
# Access control is on: the one-shot `credentials` service makes a password per process
# (`swarm credentials make`) in the `credentials` volume, the router checks them and
# allows each process only its own keys, and each process reads only its own file there.
#
# Past one host: on host A, `AGENTS=20 docker compose up router viewer world`, then copy
# the volume's files to hosts B and C (each needs launcher and its agents' agent-K); there,
# `ROUTER=tcp/HOST_A:7447 IDS=0-9 docker compose up --no-deps agents` (IDS=10-19 on C):
# the world waits for its 20 agents to join, from wherever they run.

name: bifurcating-swarm

x-swarm: &swarm
  build: .
  image: bifurcating-swarm:latest
  restart: "no"

services:
  credentials:
    <<: *swarm
    # a fresh password per process for this swarm: agents 0..AGENTS-1, the world, gs
    command: ["swarm", "credentials", "make", "/credentials", "--agents", "${AGENTS:-20}",
              "--force"]
    volumes:
      - credentials:/credentials

  router:
    <<: *swarm
    command: ["swarm", "router", "--listen", "tcp/0.0.0.0:7447",
              "--credentials", "/credentials"]
    volumes:
      - credentials:/credentials:ro
    ports:
      - "7447:7447"
    depends_on:
      credentials:
        condition: service_completed_successfully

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
              "--connect", "${ROUTER:-tcp/router:7447}", "--credentials", "/credentials",
              "--record", "/runs/flight.rec", "--json-out", "/runs/result.json",
              "--rerun", "connect=rerun+http://viewer:9876/proxy"]
    volumes:
      - runs:/runs
      - credentials:/credentials:ro
    # a realtime world runs its clock at SCHED_FIFO where permitted (--rt-priority); without
    # this it runs on at an ordinary priority and its log says so
    cap_add:
      - SYS_NICE
    depends_on:
      - router
      - viewer

  agents:
    <<: *swarm
    # this host's agents, one process each with its own credential, owned by a supervisor
    command: ["swarm", "supervise", "--ids", "${IDS:-0-19}",
              "--connect", "${ROUTER:-tcp/router:7447}", "--credentials", "/credentials"]
    volumes:
      - credentials:/credentials:ro
    depends_on:
      - router

  gs:
    <<: *swarm
    command: ["swarm", "gs", "--connect", "${ROUTER:-tcp/router:7447}",
              "--credentials", "/credentials"]
    volumes:
      - credentials:/credentials:ro
    stdin_open: true
    tty: true
    profiles: ["console"]
    depends_on:
      - world

volumes:
  runs:
  credentials:
