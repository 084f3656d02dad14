"""Test-suite settings. Under CI (``CI`` set, as ``.ci/run`` does) hypothesis draws the same
examples on every run (``derandomize``): a red CI is then a defect that reproduces, never a new
random draw; local runs keep exploring new examples."""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")
