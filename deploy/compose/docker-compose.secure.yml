# The stack of docker-compose.yml with zenoh authentication and deny-by-default access control
# (docs/security.md): every service connects as its own identity, the router routes from each
# only what it may send. Make the identities once, then start with both files:
#   slipguard secure init --out deploy/compose/secure --router tls/router:7447 \
#       --listen "tls/[::]:7447" --seen-at /etc/slipguard/secure
#   docker compose -f deploy/compose/docker-compose.yml \
#       -f deploy/compose/docker-compose.secure.yml up --build
# Operator tools on the host connect as an identity: slipguard models list --zenoh-config
# deploy/compose/secure/operator.json5 (that file dials tls/router:7447 and names its
# certificates under /etc/slipguard/secure: on the host, make a second directory with
# --router tls/127.0.0.1:7447, or edit the paths). Keep deploy/compose/secure/ out of git.
# Each container gets only the CA certificate and its own identity's files, never ca-key.pem or
# another identity's key: a compromised container can speak only as itself. The access control
# names the prefix `secure init` was given: SLIPGUARD_RIG must name the same rig, or the router
# refuses every service's messages.

services:
  router:
    command: ["-c", "/etc/slipguard/secure/router.json5"]
    volumes:
      - ./secure/ca.pem:/etc/slipguard/secure/ca.pem:ro
      - ./secure/router.json5:/etc/slipguard/secure/router.json5:ro
      - ./secure/router.pem:/etc/slipguard/secure/router.pem:ro
      - ./secure/router-key.pem:/etc/slipguard/secure/router-key.pem:ro
      - ./secure/users.txt:/etc/slipguard/secure/users.txt:ro

  sensor:
    command: ["python", "-m", "slipguard", "sensor", "--zenoh-config", "/etc/slipguard/secure/sensor.json5", "--rig", "${SLIPGUARD_RIG:-sim}"]
    healthcheck:  # status needs the monitor identity, which stays off the rig
      disable: true
    volumes:
      - ./secure/ca.pem:/etc/slipguard/secure/ca.pem:ro
      - ./secure/sensor.json5:/etc/slipguard/secure/sensor.json5:ro
      - ./secure/sensor.pem:/etc/slipguard/secure/sensor.pem:ro
      - ./secure/sensor-key.pem:/etc/slipguard/secure/sensor-key.pem:ro

  predictor:
    command:
      - python
      - -m
      - slipguard
      - predictor
      - --zenoh-config
      - /etc/slipguard/secure/predictor.json5
      - --rig
      - ${SLIPGUARD_RIG:-sim}
      - --registry
      - /models
    healthcheck:  # status needs the monitor identity, which stays off the rig
      disable: true
    volumes:
      - ./secure/ca.pem:/etc/slipguard/secure/ca.pem:ro
      - ./secure/predictor.json5:/etc/slipguard/secure/predictor.json5:ro
      - ./secure/predictor.pem:/etc/slipguard/secure/predictor.pem:ro
      - ./secure/predictor-key.pem:/etc/slipguard/secure/predictor-key.pem:ro
      - ../../runs/models:/models:ro

  controller:
    command: ["python", "-m", "slipguard", "controller", "--zenoh-config", "/etc/slipguard/secure/controller.json5", "--rig", "${SLIPGUARD_RIG:-sim}"]
    healthcheck:  # status needs the monitor identity, which stays off the rig
      disable: true
    volumes:
      - ./secure/ca.pem:/etc/slipguard/secure/ca.pem:ro
      - ./secure/controller.json5:/etc/slipguard/secure/controller.json5:ro
      - ./secure/controller.pem:/etc/slipguard/secure/controller.pem:ro
      - ./secure/controller-key.pem:/etc/slipguard/secure/controller-key.pem:ro

  arm:
    command: ["python", "-m", "slipguard", "arm", "--zenoh-config", "/etc/slipguard/secure/arm.json5", "--rig", "${SLIPGUARD_RIG:-sim}"]
    healthcheck:  # status needs the monitor identity, which stays off the rig
      disable: true
    volumes:
      - ./secure/ca.pem:/etc/slipguard/secure/ca.pem:ro
      - ./secure/arm.json5:/etc/slipguard/secure/arm.json5:ro
      - ./secure/arm.pem:/etc/slipguard/secure/arm.pem:ro
      - ./secure/arm-key.pem:/etc/slipguard/secure/arm-key.pem:ro
