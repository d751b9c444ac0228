"""
What a benchmark runs: a spec (a configuration, and its label in tables and plots) and where each
of its seeds' working folder lies. Leaf module: the benchmark, runner and cluster import it.
"""

from dataclasses import dataclass
from pathlib import Path

from sb3_pg.experiments.peers.tianshou_peer import PEER_ALGOS
from sb3_pg.zoo.config import EXPERIMENTS, UsageError

DEFAULT_SEEDS = [0, 1, 2, 3, 4]


@dataclass(frozen=True)
class Spec:
    """One configuration: what ``sb3-pg train`` gets for it, and its label in tables and plots."""

    label: str
    algo: str
    env: str
    train_args: tuple[str, ...]

    @property
    def folder(self) -> str:
        return "".join(c if c.isalnum() or c in "-_.=" else "_" for c in self.label)


def parse_spec(text: str) -> Spec:
    """
    :param text: ``NAME`` or ``ALGO:ENV``, then optionally ``@CONFIG`` and ``+key=value`` overrides
    :raises UsageError: for a spec that is neither
    """
    head, *overrides = text.split("+")
    head, _, config = head.partition("@")
    if head in EXPERIMENTS:
        exp = EXPERIMENTS[head]
        algo, env, args = exp.algo, exp.env, ["--experiment", head]
    elif head.split(":", 1)[0] in PEER_ALGOS:
        algo, env = head.split(":", 1)
        if config or overrides:
            raise UsageError(f"{text!r}: a Tianshou peer runs its example's settings (no @CONFIG, no +key=value)")
        return Spec(text, algo, env, ("--algo", algo, "--env", env))
    elif ":" in head:
        algo, env = head.split(":", 1)
        args = ["--algo", algo, "--env", env]
    else:
        raise UsageError(f"run spec {text!r} is neither an experiment name nor ALGO:ENV")
    if config:
        args += ["-conf", config]
    params = []
    for override in overrides:
        key, sep, value = override.partition("=")
        if not sep:
            raise UsageError(f"override {override!r} in {text!r} must be key=value")
        params.append(f"{key}:{value}")
    if params:
        args += ["-params", *params]
    return Spec(text, algo, env, tuple(args))


def run_folder(out: Path, spec: Spec, seed: int) -> Path:
    return out / "runs" / spec.folder / spec.env / f"seed{seed}"
