"""``python -m netem``: the ``teleop-netem`` CLI."""

from netem.cli import main

main()
