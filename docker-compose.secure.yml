# Secure variant of docker-compose.yml: mutual TLS between every service and the
# router, and the router's per-service access control (docs/security.md).
#
#   export COMPOSE_FILE=docker-compose.yml:docker-compose.secure.yml
#   docker-compose build router && docker-compose run --rm certs
#   docker-compose up --abort-on-container-exit --exit-code-from sim
#
# The one-shot `certs` step (profile "certs", so `up` does not start it and
# its exit does not abort the stack) writes a development CA and one certificate per
# service into the named volume `certs` (`safenav certs init /certs --host
# router`, skipped when the volume already holds a CA) and hands the keys to
# the users the services run as (nobody; the world runs as SAFENAV_UID). Every
# other container mounts /certs read-only. `docker-compose down -v` removes the
# volume, so the next `up` makes a fresh CA.
version: "2.4"

services:
  certs:
    image: safenav:latest
    profiles: ["certs"]
    user: "0"
    volumes:
      - certs:/certs
    command: ["sh", "-c", "test -f /certs/ca.pem || safenav certs init /certs --host router;
              chown -R nobody /certs && chown ${SAFENAV_UID:-0} /certs/sim.key /certs/sim.pem"]

  router:
    volumes:
      - certs:/certs:ro
    command: ["python", "-m", "safenav.router", "--listen", "tls/0.0.0.0:7447",
              "--tls-dir", "/certs", "--acl"]

  edf_server:
    volumes:
      - certs:/certs:ro
    command: ["python", "-m", "services.edf_server", "--mode", "client", "--connect", "tls/router:7447",
              "--tls-dir", "/certs", "--scenario", "/app/sim/scenarios/${SCENARIO:-fig1_room}.yaml"]

  planner:
    volumes:
      - certs:/certs:ro
    command: ["python", "-m", "services.planner", "--mode", "client", "--connect", "tls/router:7447",
              "--tls-dir", "/certs", "--scenario", "/app/sim/scenarios/${SCENARIO:-fig1_room}.yaml"]

  external_sensor:
    volumes:
      - certs:/certs:ro
    command: ["sh", "-c", "exec python -m services.external_sensor --mode client --connect tls/router:7447
              --tls-dir /certs --scenario /app/sim/scenarios/${SCENARIO:-fig1_room}.yaml
              $${SAFENAV_T0:+--t0 $$SAFENAV_T0}"]

  safety_filter:
    volumes:
      - certs:/certs:ro
    command: ["python", "-m", "robot.safety_filter", "--mode", "client", "--connect", "tls/router:7447",
              "--tls-dir", "/certs", "--scenario", "/app/sim/scenarios/${SCENARIO:-fig1_room}.yaml"]

  path_follower:
    volumes:
      - certs:/certs:ro
    command: ["python", "-m", "robot.path_follower", "--mode", "client", "--connect", "tls/router:7447",
              "--tls-dir", "/certs", "--scenario", "/app/sim/scenarios/${SCENARIO:-fig1_room}.yaml"]

  sim:
    volumes:
      - certs:/certs:ro
    command: ["sh", "-c", "exec python -m sim --mode client --connect tls/router:7447 --tls-dir /certs
              --scenario /app/sim/scenarios/${SCENARIO:-fig1_room}.yaml --record /out/trajectory.json
              --exit-on-done $${SAFENAV_T0:+--t0 $$SAFENAV_T0}"]

volumes:
  certs:
