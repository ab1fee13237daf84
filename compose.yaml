# The whole swarm on a host with a container engine (DESIGN.md section 2): `docker compose
# up`. Without one, `swarm up` (the native launcher) starts the same processes with the
# same commands; tests/test_compose.py checks this file against the Compose Specification
# and each command against the `swarm` CLI.
#
#   docker compose up                       the demo (20 agents), as `swarm up` runs it
#   SCENARIO=fig4_32_pitchfork AGENTS=12 docker compose up
#   docker compose run --rm gs              the console, attached to the terminal
#   http://localhost:9090                   the rerun web viewer
#
# Past one host: on host A, `AGENTS=20 docker compose up router viewer world`; on hosts B
# and C, `ROUTER=tcp/HOST_A:7447 AGENTS=10 docker compose up --no-deps agent`: the world
# waits for its 20 agents to join, from wherever they run.

name: bifurcating-swarm

x-swarm: &swarm
  build: .
  image: bifurcating-swarm:latest
  restart: "no"

services:
  router:
    # the official zenoh router, the version of the pinned eclipse-zenoh
    image: eclipse/zenoh:1.10.2
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    ports:
      - "7447:7447"

  viewer:
    <<: *swarm
    # rerun's own server: gRPC for the world's telemetry, the web viewer over HTTP
    command: ["rerun", "--serve-web", "--web-viewer-port", "9090", "--port", "9876"]
    ports:
      - "9090:9090"
      - "9876:9876"

  world:
    <<: *swarm
    command: ["swarm", "world", "${SCENARIO:-demo}",
              "--set", "agents.n=${AGENTS:-20}",
              "--connect", "${ROUTER:-tcp/router:7447}",
              "--record", "/runs/flight.rec", "--json-out", "/runs/result.json",
              "--rerun", "connect=rerun+http://viewer:9876/proxy"]
    volumes:
      - runs:/runs
    # a realtime world runs its clock at SCHED_FIFO where permitted (--rt-priority); without
    # this it runs on at an ordinary priority and its log says so
    cap_add:
      - SYS_NICE
    depends_on:
      - router
      - viewer

  agent:
    <<: *swarm
    # one service, scaled: each replica asks for any id and the world assigns one at join
    command: ["swarm", "agent", "--connect", "${ROUTER:-tcp/router:7447}",
              "--join-timeout", "120"]
    deploy:
      replicas: ${AGENTS:-20}
    depends_on:
      - router

  gs:
    <<: *swarm
    command: ["swarm", "gs", "--connect", "${ROUTER:-tcp/router:7447}"]
    stdin_open: true
    tty: true
    profiles: ["console"]
    depends_on:
      - world

volumes:
  runs:
