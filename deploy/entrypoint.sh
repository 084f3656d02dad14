#!/bin/sh
# Shape this container's eth0 with kernel netem from an emulator profile, then run the command
# as the unprivileged user `teleop`.
#   TELEOP_PROFILE  a built-in profile (teleop-netem profiles list), or unset/"none": no shaping
#   TELEOP_SIDE     a (operator end) or b (remote end): which direction of the profile is egress
#   TELEOP_DEV      interface to shape (default eth0)
# Shaping needs root with CAP_NET_ADMIN (compose: `user: root` + `cap_add: [NET_ADMIN]`); the
# daemon itself then runs as `teleop` through setpriv.
set -eu
profile="${TELEOP_PROFILE:-none}"
if [ "$profile" != "none" ]; then
    teleop-netem tc --profile "$profile" --dev "${TELEOP_DEV:-eth0}" --side "${TELEOP_SIDE:-a}" | sh
fi
if [ "$(id -u)" = "0" ]; then
    exec setpriv --reuid=teleop --regid=teleop --init-groups -- "$@"
fi
exec "$@"
