"""Genetic hyper-parameter search, as the paper (after Ultralytics' tuner).

Each generation, ``population`` children are bred from the ``n_parents`` fittest individuals of
*all* earlier generations: a parent is drawn with probability ∝ its fitness (shifted positive),
then each gene is mutated with probability ``mutation_prob`` (0.9) by a factor
1 + ``variation``·N(0, 1) (``variation`` 0.04), clipped to its range (at least one gene changes).
The first generation is the initial hyper-parameters plus mutants of them. The detector's fitness
is F = 0.1·Recall + 0.1·mAP50 + 0.8·mAP50:95 (:func:`fsactors.perception.evaluate.fitness`).

    python -m fsactors.perception.hpsearch --generations 2 --population 2 --minutes-per-trial 1
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Gene:
    """A searched hyper-parameter's range; ``integer`` genes are rounded."""

    low: float
    high: float
    integer: bool = False


# what the detector search mutates by default (TrainConfig field → range)
DETECTOR_SPACE = {
    "lr": Gene(3e-4, 2e-2),
    "weight_decay": Gene(1e-6, 1e-2),
    "size_weight": Gene(0.2, 5.0),
    "focus": Gene(0.3, 1.0),
    "warmup_frac": Gene(0.0, 0.2),
    "batch": Gene(4, 64, integer=True),
}


@dataclass
class GeneticSearch:
    space: dict[str, Gene]
    initial: dict[str, float]
    population: int = 4
    generations: int = 3
    n_parents: int = 3
    mutation_prob: float = 0.9
    variation: float = 0.04
    seed: int = 0
    history: list[tuple[dict, float]] = field(default_factory=list)

    def __post_init__(self):
        missing = set(self.space) - set(self.initial)
        if missing:
            raise ValueError(f"initial values missing for {sorted(missing)}")
        if not (0.0 <= self.mutation_prob <= 1.0) or self.variation <= 0:
            raise ValueError("mutation_prob must be in [0, 1] and variation > 0")
        self.rng = np.random.default_rng(self.seed)

    def _clip(self, hp: dict) -> dict:
        out = dict(hp)
        for k, g in self.space.items():
            v = float(np.clip(out[k], g.low, g.high))
            out[k] = int(round(v)) if g.integer else v
        return out

    def mutate(self, hp: dict) -> dict:
        """A child of ``hp``: each gene × (1 + variation·N(0,1)), with probability
        ``mutation_prob``."""
        keys = list(self.space)
        for _ in range(100):
            hit = self.rng.random(len(keys)) < self.mutation_prob
            factor = 1.0 + self.variation * self.rng.standard_normal(len(keys)) * hit
            child = self._clip({**hp, **{k: hp[k] * f for k, f in zip(keys, factor)}})
            if any(child[k] != hp[k] for k in keys):
                return child
        return child

    def select_parent(self) -> dict:
        """A parent from the ``n_parents`` best so far, drawn with weight ∝ fitness."""
        best = sorted(self.history, key=lambda h: -h[1])[:self.n_parents]
        f = np.array([b[1] for b in best])
        w = f - f.min() + 1e-6
        return best[self.rng.choice(len(best), p=w / w.sum())][0]

    def run(self, fitness_fn: Callable[[dict], float], log: Callable[[dict], None] | None = None
            ) -> tuple[dict, float]:
        """Evaluate ``generations`` x ``population`` individuals; the best (hp, fitness)."""
        init = self._clip(self.initial)
        for gen in range(self.generations):
            if gen == 0:
                children = [init] + [self.mutate(init) for _ in range(self.population - 1)]
            else:
                children = [self.mutate(self.select_parent()) for _ in range(self.population)]
            for hp in children:
                f = float(fitness_fn(hp))
                if not np.isfinite(f):
                    f = -np.inf
                self.history.append((hp, f))
                if log is not None:
                    log({"generation": gen, "fitness": f, **hp})
        return max(self.history, key=lambda h: h[1])


def main(argv: list[str] | None = None) -> int:
    import torch

    from fsactors.perception.train import TrainConfig, evaluate_model, fitness, train, \
        validation_set

    ap = argparse.ArgumentParser(description="genetic hyper-parameter search of the detector")
    ap.add_argument("--generations", type=int, default=2)
    ap.add_argument("--population", type=int, default=2)
    ap.add_argument("--minutes-per-trial", type=float, default=1.0)
    ap.add_argument("--val-images", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="hpsearch.json")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    base = TrainConfig()
    val = validation_set(args.val_images, (base.input_w, base.input_h))

    def trial(hp: dict) -> float:
        cfg = TrainConfig(**{**base.model_dump(), **hp})
        model, _ = train(cfg, args.minutes_per_trial * 60.0, seed=args.seed)
        return fitness(evaluate_model(model, val))

    search = GeneticSearch(DETECTOR_SPACE, {k: getattr(base, k) for k in DETECTOR_SPACE},
                           population=args.population, generations=args.generations,
                           seed=args.seed)
    best, f = search.run(trial, log=lambda r: print(json.dumps(r), flush=True))
    with open(args.out, "w") as fh:
        json.dump({"best": best, "fitness": f,
                   "history": [{"fitness": s, **h} for h, s in search.history]}, fh, indent=1)
    print(json.dumps({"best": best, "fitness": f}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
