# The networked stack, one container per service plus the Zenoh router,
# all from the one image of ./Dockerfile. The default scenario is the Fig. 1
# room; SCENARIO picks another shipped one (a name in sim/scenarios/). The
# world writes its trajectory to $SAFENAV_OUT/trajectory.json (default
# ./out/compose) and exits when the scenario is done.
#
#   scripts/build_wheelhouse.sh && docker-compose up --build --abort-on-container-exit --exit-code-from sim
#
# Environment: SAFENAV_BASE (base image, e.g. safenav-base:bookworm from
# scripts/build_base_image.sh), SCENARIO, SAFENAV_OUT (host folder for the
# record), SAFENAV_UID (uid the world writes as), SAFENAV_T0 (shared time
# origin of the zone timeline on the host's monotonic clock, s; containers
# share the host's CLOCK_MONOTONIC; unset: each service's own start).
#
# Faults can be injected per service through SAFENAV_FAULTS (JSON rules, see
# safenav/bus/faults.py), e.g. SAFENAV_FAULTS_EDGE for the offloaded services.
version: "2.4"

x-service: &service
  image: safenav:latest
  depends_on: [router]
  environment:
    SAFENAV_FAULTS: ${SAFENAV_FAULTS_EDGE:-}

services:
  router:
    build:
      context: .
      args:
        BASE: ${SAFENAV_BASE:-python:3.11-slim}
    image: safenav:latest
    command: ["python", "-m", "safenav.router", "--listen", "tcp/0.0.0.0:7447"]

  edf_server:
    <<: *service
    command: ["python", "-m", "services.edf_server", "--mode", "client", "--connect", "tcp/router:7447",
              "--scenario", "/app/sim/scenarios/${SCENARIO:-fig1_room}.yaml"]

  planner:
    <<: *service
    command: ["python", "-m", "services.planner", "--mode", "client", "--connect", "tcp/router:7447",
              "--scenario", "/app/sim/scenarios/${SCENARIO:-fig1_room}.yaml"]

  external_sensor:
    <<: *service
    environment:
      SAFENAV_FAULTS: ${SAFENAV_FAULTS_EDGE:-}
      SAFENAV_T0: ${SAFENAV_T0:-}
    command: ["sh", "-c", "exec python -m services.external_sensor --mode client --connect tcp/router:7447
              --scenario /app/sim/scenarios/${SCENARIO:-fig1_room}.yaml $${SAFENAV_T0:+--t0 $$SAFENAV_T0}"]

  safety_filter:
    <<: *service
    environment:
      SAFENAV_FAULTS: ""
    command: ["python", "-m", "robot.safety_filter", "--mode", "client", "--connect", "tcp/router:7447",
              "--scenario", "/app/sim/scenarios/${SCENARIO:-fig1_room}.yaml"]

  path_follower:
    <<: *service
    environment:
      SAFENAV_FAULTS: ""
    command: ["python", "-m", "robot.path_follower", "--mode", "client", "--connect", "tcp/router:7447",
              "--scenario", "/app/sim/scenarios/${SCENARIO:-fig1_room}.yaml"]

  sim:
    <<: *service
    user: "${SAFENAV_UID:-0}"
    environment:
      SAFENAV_FAULTS: ""
      SAFENAV_T0: ${SAFENAV_T0:-}
    volumes:
      - ${SAFENAV_OUT:-./out/compose}:/out
    command: ["sh", "-c", "exec python -m sim --mode client --connect tcp/router:7447
              --scenario /app/sim/scenarios/${SCENARIO:-fig1_room}.yaml --record /out/trajectory.json
              --exit-on-done $${SAFENAV_T0:+--t0 $$SAFENAV_T0}"]
