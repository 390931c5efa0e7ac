"""Body shapes of the sample characters: the default body and seeded random adults."""

from __future__ import annotations

from typing import Any

from dynsurf.data.sample.body import DEFAULT_PHENOTYPE
from dynsurf.errors import InputError

ADULT_AGE_YEARS = (18.0, 70.0)


def sample_phenotypes(model: Any, count: int, seed: int) -> list[dict[str, float]]:
    """`count` phenotypes: the first is `DEFAULT_PHENOTYPE`, the others are adult men and
    women (18-70 years, either sex with probability 1/2) drawn from anny's own calibrated
    shape distribution (height, weight, muscle and proportions conditioned on age and
    gender, fitted to WHO statistics), deterministically from `seed`."""
    if count < 1:
        raise InputError(f"body count must be at least 1, got {count}")
    out = [dict(DEFAULT_PHENOTYPE)]
    if count == 1:
        return out
    import torch
    from anny.shape_distribution import SimpleShapeDistribution

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed))
        age = torch.distributions.Uniform(
            torch.tensor(ADULT_AGE_YEARS[0], dtype=model.dtype),
            torch.tensor(ADULT_AGE_YEARS[1], dtype=model.dtype),
        )
        # clearly male or female bodies (anny's gender 0 or 1) rather than blends of both
        gender = torch.distributions.Bernoulli(probs=torch.tensor(0.5, dtype=model.dtype))
        dist = SimpleShapeDistribution(
            model, morphological_age_distribution=age, gender_distribution=gender
        )
        _, kwargs = dist.sample(count - 1)
    for i in range(count - 1):
        out.append(
            {k: round(float(min(1.0, max(0.0, kwargs[k][i]))), 4) for k in model.phenotype_labels}
        )
    return out
