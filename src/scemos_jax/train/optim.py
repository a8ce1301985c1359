"""The optimiser from `config.optimizer`: Adam/AdamW, linear warm-up, cosine/constant decay, clipping;
restricted to the modules `config.train_only` names (fine-tuning part of a model)."""

from __future__ import annotations

import jax
import ml_collections
import optax

from scemos_jax.errors import ScemosError


def learning_rate_schedule(opt: ml_collections.ConfigDict, total_steps: int) -> optax.Schedule:
    """lr(count) where count = updates already applied (optax counts from 0, our steps from 1)."""
    warmup = int(opt.warmup_steps)
    peak = float(opt.lr)
    if opt.decay == "constant":
        after = optax.constant_schedule(peak)
    elif opt.decay == "cosine":
        decay_steps = max(int(total_steps) - warmup, 1)
        after = optax.cosine_decay_schedule(peak, decay_steps, alpha=float(opt.get("final_lr_fraction", 0.0)))
    else:
        raise ScemosError(f"config.optimizer.decay must be 'constant' or 'cosine', got {opt.decay!r}")
    if warmup <= 0:
        return after
    # Warm-up starts at peak/warmup rather than 0 so the first update is not wasted.
    ramp = optax.linear_schedule(peak / warmup, peak, warmup)
    return optax.join_schedules([ramp, after], [warmup])


def make_optimizer(opt: ml_collections.ConfigDict, total_steps: int) -> optax.GradientTransformation:
    schedule = learning_rate_schedule(opt, total_steps)
    name = str(opt.name).lower()
    if name == "adam":
        core = optax.adam(schedule, b1=float(opt.b1), b2=float(opt.b2))
    elif name == "adamw":
        core = optax.adamw(schedule, b1=float(opt.b1), b2=float(opt.b2), weight_decay=float(opt.weight_decay))
    else:
        raise ScemosError(f"config.optimizer.name must be 'adam' or 'adamw', got {opt.name!r}")
    if float(opt.clip_norm) > 0:
        return optax.chain(optax.clip_by_global_norm(float(opt.clip_norm)), core)
    return core


def trained_modules(config) -> tuple[str, ...]:
    """The top-level parameter modules `config.train_only` names; () trains everything."""
    return tuple(m.strip() for m in str(config.get("train_only", "") or "").split(",") if m.strip())


def restrict(tx: optax.GradientTransformation, modules: tuple[str, ...]) -> optax.GradientTransformation:
    """`tx` on the parameters under `modules` (top-level names); every other parameter gets a zero
    update (no optimiser state is kept for it). `modules` () returns `tx` itself."""
    if not modules:
        return tx

    def labels(params):
        missing = [m for m in modules if m not in params]
        if missing:
            raise ScemosError(f"config.train_only names {', '.join(missing)}, which the model does not have "
                              f"(its modules: {', '.join(sorted(params))})")
        return {k: jax.tree.map(lambda _: "train" if k in modules else "frozen", v) for k, v in params.items()}

    return optax.multi_transform({"train": tx, "frozen": optax.set_to_zero()}, labels)


def training_optimizer(config: ml_collections.ConfigDict) -> optax.GradientTransformation:
    """The optimiser a run of `config` trains with (and its checkpoints' optimiser state has)."""
    return restrict(make_optimizer(config.optimizer, int(config.total_steps)), trained_modules(config))
