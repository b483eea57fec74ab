# slabfit developer commands. `./setup.sh` installs everything first.
PY := .venv/bin/python

.PHONY: test test-full sample samples benchmarks

# The CI suite: everything, with slow physics at reduced size (SLABFIT_SLOW=reduced).
test:
	SLABFIT_SLOW=reduced $(PY) -m pytest -q

# Slow physics and benchmarks at full size.
test-full:
	SLABFIT_SLOW=full $(PY) -m pytest -q

# The main job on a bundled sample.
sample:
	.venv/bin/slabfit phase describe "0.9*vmf:25+0.1*hg:-0.3" --json

# Regenerate the bundled sample acquisitions and samples/README.md (a few minutes on 2 cores).
samples:
	$(PY) samples/make_samples.py
