# The remote and operator daemons on one Docker network, the link between them shaped by
# kernel netem generated from an emulator profile:
#   TELEOP_PROFILE=5g-single docker compose -f deploy/docker-compose.yml up --build
# Each end shapes its own egress (+ ingress via ifb) with its side of the profile, so ONE end
# carrying the whole profile is enough: the remote (side b) shapes, the operator does not.
# Plain TCP/UDP on a private Docker network, so every command says --insecure (a loud warning);
# across a real network use TLS certificates instead: docs/security.md.
# The live view: `viewer` is Rerun's web viewer and gRPC proxy; both daemons stream their
# domain to it (--viz connect, one recording: its id comes from the session), so once up open
#   http://localhost:9090/?url=rerun%2Bhttp%3A%2F%2Flocalhost%3A9876%2Fproxy
# (the page on 9090 reads the gRPC proxy on 9876). The view traffic runs on networks of its
# own (view-remote, view-operator: eth1), so the shaped eth0 carries only the daemons' link,
# and the daemons share no network but `teleop` (their names resolve to its addresses only).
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
  viewer:
    <<: *teleop
    networks: [view-remote, view-operator]
    ports:
      - ${TELEOP_VIEWER_WEB_PORT:-9090}:9090  # the web viewer (HTTP)
      - ${TELEOP_VIEWER_GRPC_PORT:-9876}:9876  # the gRPC proxy the page and the daemons use
    command:
      - rerun
      - --serve-web
      - --bind
      - 0.0.0.0
      - --port
      - "9876"
      - --web-viewer-port
      - "9090"
      - --server-memory-limit
      - 1GiB  # what it keeps for a browser that connects late; the oldest goes first

  remote:
    <<: *teleop
    user: root  # shapes eth0, then drops to `teleop` (entrypoint.sh)
    cap_add: [NET_ADMIN]
    networks:
      teleop: {priority: 100}  # connected first: eth0, the shaped link
      view-remote: {priority: 10}  # eth1
    environment:
      <<: *env
      TELEOP_PROFILE: ${TELEOP_PROFILE:-5g-single}
      TELEOP_SIDE: b
    depends_on: [viewer]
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
      - --viz
      - connect
      - --viz-address
      - rerun+http://viewer:9876/proxy

  operator:
    <<: *teleop
    user: root
    cap_add: [NET_ADMIN]
    networks: &operator-networks
      teleop: {priority: 100}
      view-operator: {priority: 10}
    environment:
      <<: *env
      TELEOP_PROFILE: none  # the remote shapes both directions of the link
      TELEOP_SIDE: a
    depends_on: [remote, viewer]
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
      - --viz
      - connect
      - --viz-address
      - rerun+http://viewer:9876/proxy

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
    networks: *operator-networks
    depends_on: [netem, viewer]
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
      - --viz
      - connect
      - --viz-address
      - rerun+http://viewer:9876/proxy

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
  view-remote: {}
  view-operator: {}
