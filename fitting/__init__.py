"""From a measurement and a forward model to phase-function fits and posteriors."""
