# A fleet across two hosts' networks: the edge (its router and the offloaded
# services) on network `edge`, two robots' onboard nodes (filter, follower,
# world) on network `robots` behind a router of their own, and the two routers
# meshed router-to-router over network `link` — the only path between the two
# networks. Cutting `link` (docker network disconnect) separates robots from
# edge: every robot keeps its last field and keeps filtering (its pose and its
# reference are onboard), and picks up the edge again when the link heals. The robots
# see each other (`--neighbours`: each filter reads the other's announcement on
# safenav/<robot>/announce), through their own router: the cut does not blind them.
#
#   scripts/build_wheelhouse.sh && docker-compose -f docker-compose.fleet.yml build edge-router
#   docker-compose -f docker-compose.fleet.yml up --abort-on-container-exit
#
# Environment as docker-compose.yml (SAFENAV_BASE, SAFENAV_OUT, SAFENAV_UID,
# SAFENAV_T0), plus SAFENAV_FLEET_PORT: the robot router's port on the host's
# loopback (a monitor or a test connects there; default 17447). The scenario is
# the shipped two-robot sim/scenarios/fleet_corridor.yaml.
version: "2.4"

x-edge: &edge
  image: safenav:latest
  depends_on: [edge-router]
  networks: [edge]

x-onboard: &onboard
  image: safenav:latest
  depends_on: [robot-router]
  networks: [robots]
  environment:
    SAFENAV_T0: ${SAFENAV_T0:-}

networks:
  edge: {}
  robots: {}
  link: {}

services:
  edge-router:
    build:
      context: .
      args:
        BASE: ${SAFENAV_BASE:-python:3.11-slim}
    image: safenav:latest
    networks: [edge, link]
    command: ["python", "-m", "safenav.router", "--listen", "tcp/0.0.0.0:7447"]

  robot-router:
    image: safenav:latest
    networks: [robots, link]
    ports: ["127.0.0.1:${SAFENAV_FLEET_PORT:-17447}:7447"]
    command: ["python", "-m", "safenav.router", "--listen", "tcp/0.0.0.0:7447",
              "--connect", "tcp/edge-router:7447"]

  edf_server:
    <<: *edge
    command: ["python", "-m", "services.edf_server", "--mode", "client",
              "--connect", "tcp/edge-router:7447", "--scenario", "/app/sim/scenarios/fleet_corridor.yaml"]

  planner:
    <<: *edge
    command: ["python", "-m", "services.planner", "--mode", "client",
              "--connect", "tcp/edge-router:7447", "--scenario", "/app/sim/scenarios/fleet_corridor.yaml"]

  external_sensor:
    <<: *edge
    environment:
      SAFENAV_T0: ${SAFENAV_T0:-}
    command: ["sh", "-c", "exec python -m services.external_sensor --mode client
              --connect tcp/edge-router:7447 --scenario /app/sim/scenarios/fleet_corridor.yaml
              $${SAFENAV_T0:+--t0 $$SAFENAV_T0}"]

  r1-filter:
    <<: *onboard
    command: ["python", "-m", "robot.safety_filter", "--robot", "r1", "--mode", "client",
              "--connect", "tcp/robot-router:7447", "--scenario", "/app/sim/scenarios/fleet_corridor.yaml",
              "--neighbours"]

  r1-follower:
    <<: *onboard
    command: ["python", "-m", "robot.path_follower", "--robot", "r1", "--mode", "client",
              "--connect", "tcp/robot-router:7447", "--scenario", "/app/sim/scenarios/fleet_corridor.yaml"]

  r1-sim:
    <<: *onboard
    user: "${SAFENAV_UID:-0}"
    volumes:
      - ${SAFENAV_OUT:-./out/compose-fleet}:/out
    command: ["sh", "-c", "exec python -m sim --robot r1 --mode client --connect tcp/robot-router:7447
              --scenario /app/sim/scenarios/fleet_corridor.yaml
              --record /out/r1/trajectory.json --exit-on-done $${SAFENAV_T0:+--t0 $$SAFENAV_T0}"]

  r2-filter:
    <<: *onboard
    command: ["python", "-m", "robot.safety_filter", "--robot", "r2", "--mode", "client",
              "--connect", "tcp/robot-router:7447", "--scenario", "/app/sim/scenarios/fleet_corridor.yaml",
              "--neighbours"]

  r2-follower:
    <<: *onboard
    command: ["python", "-m", "robot.path_follower", "--robot", "r2", "--mode", "client",
              "--connect", "tcp/robot-router:7447", "--scenario", "/app/sim/scenarios/fleet_corridor.yaml"]

  r2-sim:
    <<: *onboard
    user: "${SAFENAV_UID:-0}"
    volumes:
      - ${SAFENAV_OUT:-./out/compose-fleet}:/out
    command: ["sh", "-c", "exec python -m sim --robot r2 --mode client --connect tcp/robot-router:7447
              --scenario /app/sim/scenarios/fleet_corridor.yaml
              --record /out/r2/trajectory.json --exit-on-done $${SAFENAV_T0:+--t0 $$SAFENAV_T0}"]
