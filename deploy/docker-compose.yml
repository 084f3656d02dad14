# The remote and operator daemons on one Docker network, the link between them shaped by
# kernel netem generated from an emulator profile:
#   TELEOP_PROFILE=5g-single docker compose -f deploy/docker-compose.yml up --build
# Each end shapes its own egress (+ ingress via ifb) with its side of the profile, so ONE end
# carrying the whole profile is enough: the remote (side b) shapes, the operator does not.
# Plain TCP/UDP on a private Docker network, so every command says --insecure (a loud warning);
# across a real network use TLS certificates instead: docs/security.md.
# Profiles (optional):  --profile userspace  the userspace emulator between them instead
#                       --profile router     a Zenoh router (multi-host / multi-session)
name: teleop

x-teleop: &teleop
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  image: teleop-mmt:latest
  environment: &env
    TELEOP_SESSION: ${TELEOP_SESSION:-demo}
  networks: [teleop]

services:
  remote:
    <<: *teleop
    user: root  # shapes eth0, then drops to `teleop` (entrypoint.sh)
    cap_add: [NET_ADMIN]
    environment:
      <<: *env
      TELEOP_PROFILE: ${TELEOP_PROFILE:-5g-single}
      TELEOP_SIDE: b
    command:
      - teleop-remote
      - run
      - --insecure
      - --session
      - ${TELEOP_SESSION:-demo}
      - --listen
      - tcp/0.0.0.0:7447
      - --listen
      - udp/0.0.0.0:7447

  operator:
    <<: *teleop
    user: root
    cap_add: [NET_ADMIN]
    environment:
      <<: *env
      TELEOP_PROFILE: none  # the remote shapes both directions of the link
      TELEOP_SIDE: a
    depends_on: [remote]
    command:
      - teleop-operator
      - run
      - --insecure
      - --session
      - ${TELEOP_SESSION:-demo}
      - --connect
      - tcp/remote:7447
      - --connect
      - udp/remote:7447

  # --profile userspace: the operator connects to the proxy, which forwards to the remote
  # through the userspace emulator (no NET_ADMIN needed).
  netem:
    <<: *teleop
    profiles: [userspace]
    depends_on: [remote]
    command:
      - teleop-netem
      - proxy
      - --profile
      - ${TELEOP_PROFILE:-5g-single}
      - --tcp
      - 0.0.0.0:7447=remote:7447
      - --udp
      - 0.0.0.0:7447=remote:7447
      - --quiet

  operator-userspace:
    <<: *teleop
    profiles: [userspace]
    depends_on: [netem]
    command:
      - teleop-operator
      - run
      - --insecure
      - --session
      - ${TELEOP_SESSION:-demo}
      - --connect
      - tcp/netem:7447
      - --connect
      - udp/netem:7447

  # --profile router: a Zenoh router; run the daemons with --mode client --connect tcp/router:7447
  router:
    <<: *teleop
    profiles: [router]
    command:
      - teleop-router
      - --insecure
      - --listen
      - tcp/0.0.0.0:7447
      - --listen
      - udp/0.0.0.0:7447

networks:
  teleop: {}
