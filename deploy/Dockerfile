# One image for every role: teleop-remote, teleop-operator, teleop-netem, teleop-router.
FROM python:3.11-slim

# iproute2: `tc` and `ip` for the kernel netem shaping done by entrypoint.sh
RUN apt-get update \
    && apt-get install -y --no-install-recommends iproute2 \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/teleop
COPY pyproject.toml README.md ./
COPY shared ./shared
COPY operator_daemon ./operator_daemon
COPY remote_daemon ./remote_daemon
COPY netem ./netem
COPY bench ./bench
RUN pip install --no-cache-dir . \
    && teleop-netem profiles list >/dev/null

COPY deploy/entrypoint.sh /usr/local/bin/teleop-entrypoint
RUN chmod 0755 /usr/local/bin/teleop-entrypoint \
    && useradd --create-home --uid 10001 teleop

# tc needs CAP_NET_ADMIN: the entrypoint shapes eth0 as root, then drops to USER teleop
# through setpriv (see entrypoint.sh). Without TELEOP_PROFILE it never needs root.
USER teleop
WORKDIR /home/teleop
ENTRYPOINT ["teleop-entrypoint"]
CMD ["teleop-remote", "--help"]
