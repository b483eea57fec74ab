"""The size the slow tests run at: ``SLABFIT_SLOW=full`` for the whole size, anything else (CI's
``reduced``, the default) for the reduced one (README, "Tests")."""

from __future__ import annotations

import os

#: True under ``SLABFIT_SLOW=full``: the slow tests' full-size cases and checks run too.
FULL = os.environ.get("SLABFIT_SLOW", "reduced") == "full"
