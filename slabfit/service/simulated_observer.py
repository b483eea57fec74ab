"""Simulated observers that take part through the same HTTP API as people (for tests and planning).

Each one opens its session's state, fetches its trials in order and answers
each from the stimulus set's distances with a set inconsistency (the flip
rate; ``analysis.observers.flip_probability_for_consistency`` turns the
paper's 75.94 % consistency into one), posting every answer as the browser
page does. ``stop_after`` leaves a session part-way, to exercise resuming.
"""

from __future__ import annotations

import time

import httpx
import numpy as np

from analysis.observers import simulated_choice

__all__ = ["simulate_observer"]


def simulate_observer(base_url: str, observer_id: str, distances, inconsistency: float, seed: int = 0,
                      stop_after: int | None = None, client: httpx.Client | None = None,
                      response_ms: float = 1500.0) -> dict:
    """Answer ``observer_id``'s remaining trials; returns ``{"answered", "duplicates", "next_position"}``."""
    if not 0.0 <= inconsistency <= 0.5:
        raise ValueError(f"`inconsistency` = {inconsistency} must be in [0, 0.5]")
    rng = np.random.default_rng(seed)
    d = np.asarray(distances, dtype=np.float64)
    own = client is None
    client = client or httpx.Client(base_url=base_url, timeout=30)
    answered = duplicates = 0
    try:
        state = client.get(f"/api/observe/{observer_id}/state").raise_for_status().json()
        position = state["next_position"]
        while position < state["n_trials"] and (stop_after is None or answered < stop_after):
            batch = client.get(f"/api/observe/{observer_id}/trials",
                               params={"start": position, "count": 200}).raise_for_status().json()
            for trial in batch:
                if stop_after is not None and answered >= stop_after:
                    break
                choice = simulated_choice(d, trial["reference"], trial["left"], trial["right"], inconsistency, rng)
                now = time.time()
                result = client.post(f"/api/observe/{observer_id}/responses", json={
                    "position": trial["position"], "key": "q" if choice == "left" else "p",
                    "response_ms": response_ms, "shown_at": now - response_ms / 1000.0, "answered_at": now,
                    "simulated": True}).raise_for_status().json()
                answered += 1
                duplicates += bool(result["duplicate"])
                position = result["next_position"]
            if not batch:
                break
        return {"answered": answered, "duplicates": duplicates, "next_position": position}
    finally:
        if own:
            client.close()
