# The slipguard stack on one machine: a zenoh router and the four services as its clients.
#   docker compose -f deploy/compose/docker-compose.yml up --build
# Models come from the registry runs/models of the checkout (`slipguard train --registry
# runs/models` writes it); the router's port 7447 is published on the host, so the operator
# tools run there: `slipguard status`, `slipguard models list`, ...
# README.md in this folder: the multi-machine lab layout. Two rigs on one network: give each its
# own rig name (the key prefix slipguard/<rig>), e.g. SLIPGUARD_RIG=rig2 docker compose ... up.
# Each service's healthcheck is `slipguard status --expect <it>` through the router (its
# liveliness token and health reply; a name answered twice fails it too).

name: slipguard

# ZENOH_VERSION pins the router image and the zenoh wheel in the slipguard image to one release.

# What every slipguard service shares: the one image, the client config, the router.
x-service: &service
  image: slipguard:latest
  build:
    context: ../..
    dockerfile: deploy/compose/Dockerfile
    args:
      ZENOH_VERSION: ${ZENOH_VERSION:-1.10.2}  # the router's release too
  init: true
  restart: on-failure
  depends_on:
    router:
      condition: service_started  # the services wait for each other's readiness themselves
  volumes:
    - ./client.json5:/etc/slipguard/client.json5:ro

services:
  router:
    image: eclipse/zenoh:${ZENOH_VERSION:-1.10.2}
    command: ["-c", "/etc/zenoh/router.json5"]
    init: true
    restart: unless-stopped
    ports:
      - "7447:7447/tcp"
    volumes:
      - ./router.json5:/etc/zenoh/router.json5:ro

  sensor:
    <<: *service
    command: ["python", "-m", "slipguard", "sensor", "--zenoh-config", "/etc/slipguard/client.json5", "--rig", "${SLIPGUARD_RIG:-sim}"]
    healthcheck:
      test: ["CMD", "python", "-m", "slipguard", "status", "--zenoh-config", "/etc/slipguard/client.json5", "--rig", "${SLIPGUARD_RIG:-sim}", "--expect", "sensor"]
      interval: 15s
      timeout: 30s
      start_period: 120s
      retries: 3

  predictor:
    <<: *service
    command:
      - python
      - -m
      - slipguard
      - predictor
      - --zenoh-config
      - /etc/slipguard/client.json5
      - --rig
      - ${SLIPGUARD_RIG:-sim}
      - --registry
      - /models
    healthcheck:
      test: ["CMD", "python", "-m", "slipguard", "status", "--zenoh-config", "/etc/slipguard/client.json5", "--rig", "${SLIPGUARD_RIG:-sim}", "--expect", "predictor"]
      interval: 15s
      timeout: 30s
      start_period: 120s
      retries: 3
    volumes:
      - ./client.json5:/etc/slipguard/client.json5:ro
      # Read-only: swaps over the models queryable live in the predictor's memory. An empty
      # or unmounted registry stops the predictor with one line saying so.
      - ../../runs/models:/models:ro

  controller:
    <<: *service
    command: ["python", "-m", "slipguard", "controller", "--zenoh-config", "/etc/slipguard/client.json5", "--rig", "${SLIPGUARD_RIG:-sim}"]
    healthcheck:
      test: ["CMD", "python", "-m", "slipguard", "status", "--zenoh-config", "/etc/slipguard/client.json5", "--rig", "${SLIPGUARD_RIG:-sim}", "--expect", "controller"]
      interval: 15s
      timeout: 30s
      start_period: 120s
      retries: 3

  arm:
    <<: *service
    command: ["python", "-m", "slipguard", "arm", "--zenoh-config", "/etc/slipguard/client.json5", "--rig", "${SLIPGUARD_RIG:-sim}"]
    healthcheck:
      test: ["CMD", "python", "-m", "slipguard", "status", "--zenoh-config", "/etc/slipguard/client.json5", "--rig", "${SLIPGUARD_RIG:-sim}", "--expect", "arm"]
      interval: 15s
      timeout: 30s
      start_period: 120s
      retries: 3
