# slabfit developer commands. `./setup.sh` installs everything first.
PY := .venv/bin/python

.PHONY: test test-full sample samples benchmarks

# The CI suite: everything, with slow physics at reduced size (SLABFIT_SLOW=reduced).
test:
	SLABFIT_SLOW=reduced $(PY) -m pytest -q

# Slow physics and benchmarks at full size.
test-full:
	SLABFIT_SLOW=full $(PY) -m pytest -q

# The main job on a bundled sample: contours and shape class, then the best fit (results in out/).
sample:
	mkdir -p out
	.venv/bin/slabfit contours samples/soap_hg.dng --json out/soap_hg.contours.json --png out/soap_hg.contours.png
	.venv/bin/slabfit fit samples/soap_hg.dng --family hg,vmf --photons 10000 --evaluations 20 --posterior --json out/soap_hg.fit.json --report out/soap_hg.fit.html

# Regenerate the bundled sample acquisitions and samples/README.md (a few minutes on 2 cores).
samples:
	$(PY) samples/make_samples.py
