"""A 2-D grasp-like study: 30 trials of unscented Bayesian optimisation over a hand offset.

The "grasp quality" over the offset (dx, dy) in mm has a broad, forgiving bump and a higher but
narrow peak right next to a disc where the hand hits the object (a collision, with more contacts
the deeper the hand goes). The observed incumbent is the best quality seen; the unscented one is
the observed point whose neighbourhood (the arm's positioning error, input_noise) the model rates
best, with u(x) the quality expected there under that error: near the narrow peak u(x) is far
below the quality observed.

    python examples/grasp_like.py [URL]        # URL defaults to $UBO_URL, then http://127.0.0.1:8080
"""

from __future__ import annotations

import math
import sys
import time
from typing import Dict

import ubo

DISC = (-5.0, 0.0, 8.0)  # centre dx, dy and radius of the collision disc, mm


def grasp_quality(p: Dict[str, float]) -> float:
    """Quality of a grasp at offset p; raises ubo.Collision inside the disc."""
    dx, dy = p["dx"], p["dy"]
    depth = DISC[2] - math.hypot(dx - DISC[0], dy - DISC[1])
    if depth > 0:
        raise ubo.Collision(1 + int(depth // 2))
    broad = 0.6 * math.exp(-((dx - 15) ** 2 + (dy - 12) ** 2) / (2 * 10.0**2))
    narrow = 0.85 * math.exp(-((dx - 4.5) ** 2 + dy**2) / (2 * 2.0**2))
    return broad + narrow


def main() -> None:
    url = sys.argv[1] if len(sys.argv) > 1 else None
    with ubo.Client(url) as client:
        study = client.create_study(
            "grasp-like",
            {"dx": (-30.0, 30.0), "dy": (-30.0, 30.0)},
            strategy="ubo",
            initial_design=10,
            budget=30,
            seed=1,
            metadata={"example": "grasp_like.py"},
        )
        start = time.monotonic()
        best = study.optimize(grasp_quality)  # until the budget of 30 is spent
        elapsed = time.monotonic() - start
        trials = study.trials()
        collisions = sum(1 for t in trials if t.outcome is not None and t.outcome.kind == "collision")
        print(f"study {study.id} at {client.url}: {len(trials)} trials, {collisions} collisions, {elapsed:.1f} s")
        if best.observed is None or best.unscented is None:
            print("nothing observed")
            return
        o, u = best.observed, best.unscented
        print(
            f"observed best:  trial {o.trial_id}, dx {o.parameters['dx']:6.2f} dy {o.parameters['dy']:6.2f} mm,"
            f" quality {o.value:.4f}"
        )
        print(
            f"unscented best: trial {u.trial_id}, dx {u.parameters['dx']:6.2f} dy {u.parameters['dy']:6.2f} mm,"
            f" u(x) {u.value:.4f} (observed {u.target:.4f})"
        )


if __name__ == "__main__":
    main()
