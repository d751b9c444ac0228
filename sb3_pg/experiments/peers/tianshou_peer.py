"""
Tianshou's TRPO, NPG and REINFORCE as benchmark peers: ``sb3-pg benchmark --runs
tianshou_trpo:Hopper-v5`` (or ``tianshou_npg:``, ``tianshou_reinforce:``) trains Tianshou 2.0.1
(``pip install "tianshou==2.0.1"``, the ``peers`` extra) with the settings of its own MuJoCo examples
(``examples/mujoco/mujoco_{trpo,npg,reinforce}.py`` in thu-ml/tianshou), through Tianshou's own
trainer, and writes what our runs write: ``progress.csv`` with ``time/iterations``,
``time/total_timesteps``, ``time/time_elapsed``, ``time/fps`` and ``rollout/ep_rew_mean`` (the
mean return of the last 100 finished training episodes) after each collect, in
``<folder>/tianshou_<algo>/<env>_1/``, and the final policy with its observation statistics
(``policy.pth``) for the benchmark's deterministic evaluation (:func:`evaluate`).

The examples' settings (TRPO and NPG alike): 16 training envs, 1024 steps a collect, one
full-batch update per collect; a 64-64 tanh actor with a state-independent log-std starting at
-0.5, orthogonal initialisation (gain sqrt 2, biases 0) and the mean's last layer scaled by 0.01;
the same 64-64 tanh critic, fitted by 20 full-batch Adam steps per update at 1e-3, decayed
linearly to 0 over the run; gamma 0.99, GAE 0.95, return scaling (value targets over a running
std of returns), advantage normalisation; observations normalised by a running mean and std of
the training envs (frozen for evaluation); Gaussian means unbounded, actions clipped to [-1, 1] and
scaled to the box (the std is relative to its half-range).
TRPO: max KL 0.01, backtracking by 0.8 at most 10 times; NPG: a natural step of fixed size 0.1.
REINFORCE: 10 training envs, 2048 steps a collect, Adam 1e-3 on the actor (decayed linearly),
standardised discounted returns, no critic, actions squashed by tanh.

Where this runner departs from the examples (said in docs/benchmarks.md too): the run is the
benchmark's budget (``-n``, 1M by default: the examples run 100 epochs of 30,000 steps) and the
learning rate decays over it; no test episodes during training (the examples test 10 episodes
each epoch; the benchmark evaluates the final policy once, deterministically); the training
envs are Tianshou's in-process ``DummyVectorEnv`` (its worker-process ``ShmemVectorEnv`` gives the
same numbers and was slower on 2 cores); one torch thread. There are no checkpoints: a killed
run starts again.
"""

import argparse
import collections
import csv
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from sb3_pg.zoo.config import import_extra

#: Our spec names of Tianshou's algorithms
PEER_ALGOS = ("tianshou_trpo", "tianshou_npg", "tianshou_reinforce")
DEFAULT_TIMESTEPS = 1_000_000
#: The examples' settings, per algorithm
SETTINGS: dict[str, dict[str, Any]] = {
    "tianshou_trpo": dict(n_envs=16, collect_steps=1024, lr=1e-3, bound="clip", max_kl=0.01, backtrack_coeff=0.8,
                          max_backtracks=10, optim_critic_iters=20, gae_lambda=0.95),
    "tianshou_npg": dict(n_envs=16, collect_steps=1024, lr=1e-3, bound="clip", trust_region_size=0.1,
                         optim_critic_iters=20, gae_lambda=0.95),
    "tianshou_reinforce": dict(n_envs=10, collect_steps=2048, lr=1e-3, bound="tanh"),
}
GAMMA = 0.99
HIDDEN = (64, 64)
LOG_STD_INIT = -0.5
BUFFER_SIZE = 4096


def _import_tianshou() -> Any:
    return import_extra("tianshou", 'tianshou_* runs need Tianshou: pip install "tianshou==2.0.1"')


def build(algo: str, env_id: str, total_timesteps: int) -> Any:
    """:return: Tianshou's algorithm for ``algo`` on ``env_id`` with its example's settings"""
    import gymnasium as gym
    import torch
    from tianshou.algorithm import NPG, TRPO, Reinforce
    from tianshou.algorithm.modelfree.reinforce import ProbabilisticActorPolicy
    from tianshou.algorithm.optim import AdamOptimizerFactory, LRSchedulerFactoryLinear
    from tianshou.utils.net.common import Net
    from tianshou.utils.net.continuous import ContinuousActorProbabilistic, ContinuousCritic
    from torch.distributions import Independent, Normal

    settings = SETTINGS[algo]
    env = gym.make(env_id)
    observation_shape, action_shape = tuple(env.observation_space.shape or ()), tuple(env.action_space.shape or ())
    actor = ContinuousActorProbabilistic(
        preprocess_net=Net(state_shape=observation_shape, hidden_sizes=HIDDEN, activation=torch.nn.Tanh),
        action_shape=action_shape, unbounded=True)
    torch.nn.init.constant_(actor.sigma_param, LOG_STD_INIT)
    modules = list(actor.modules())
    critic = None
    if algo != "tianshou_reinforce":
        critic = ContinuousCritic(preprocess_net=Net(state_shape=observation_shape, hidden_sizes=HIDDEN,
                                                     activation=torch.nn.Tanh))
        modules += list(critic.modules())
    for module in modules:
        if isinstance(module, torch.nn.Linear):
            torch.nn.init.orthogonal_(module.weight, gain=np.sqrt(2))
            torch.nn.init.zeros_(module.bias)
    for module in actor.mu.modules():  # initial means near 0
        if isinstance(module, torch.nn.Linear):
            torch.nn.init.zeros_(module.bias)
            module.weight.data.copy_(0.01 * module.weight.data)
    collects = int(np.ceil(total_timesteps / settings["collect_steps"]))
    optim = AdamOptimizerFactory(lr=settings["lr"]).with_lr_scheduler_factory(
        LRSchedulerFactoryLinear(max_epochs=1, epoch_num_steps=collects * settings["collect_steps"],
                                 collection_step_num_env_steps=settings["collect_steps"]))

    def gaussian(loc_scale: tuple[Any, Any]) -> Any:
        loc, scale = loc_scale
        return Independent(Normal(loc, scale), 1)

    policy = ProbabilisticActorPolicy(actor=actor, dist_fn=gaussian, action_space=env.action_space, action_scaling=True,
                                      action_bound_method=settings["bound"], deterministic_eval=True)
    # Any: the keyword dicts mix policies, critics, factories and numbers
    common: dict[str, Any] = dict(policy=policy, optim=optim, gamma=GAMMA)
    algorithm: Any
    if algo == "tianshou_reinforce":
        algorithm = Reinforce(**common, return_standardization=True)
    else:
        on_policy: dict[str, Any] = dict(common, critic=critic, gae_lambda=settings["gae_lambda"], return_scaling=True,
                         advantage_normalization=True, optim_critic_iters=settings["optim_critic_iters"])
        if algo == "tianshou_trpo":
            algorithm = TRPO(**on_policy, max_kl=settings["max_kl"], backtrack_coeff=settings["backtrack_coeff"],
                             max_backtracks=settings["max_backtracks"])
        else:
            algorithm = NPG(**on_policy, trust_region_size=settings["trust_region_size"])
    env.close()  # read for its spaces only
    return algorithm


def run_folder(out: Path, algo: str, env_id: str) -> Path:
    """:return: the folder of one run's logs under ``-f``, laid out as rl-zoo's (``<algo>/<env>_1``)"""
    return out / algo / f"{env_id}_1"


def train(algo: str, env_id: str, seed: int, out: Path, total_timesteps: int) -> Path:
    """Train one run; :return: its folder (``progress.csv``, ``policy.pth``, ``config.json``)"""
    _import_tianshou()
    import gymnasium as gym
    import torch
    from tianshou.data import Collector, CollectStats, VectorReplayBuffer
    from tianshou.env import DummyVectorEnv, VectorEnvNormObs
    from tianshou.trainer import OnPolicyTrainerParams

    torch.set_num_threads(1)
    settings = SETTINGS[algo]
    folder = run_folder(out, algo, env_id)
    folder.mkdir(parents=True, exist_ok=True)
    np.random.seed(seed)
    torch.manual_seed(seed)
    algorithm = build(algo, env_id, total_timesteps)
    envs = DummyVectorEnv([lambda: gym.make(env_id) for _ in range(settings["n_envs"])])
    envs.seed(seed)
    train_envs = VectorEnvNormObs(envs)
    recorder = _ProgressRecorder(folder / "progress.csv", settings["collect_steps"])

    class RecordingCollector(Collector[CollectStats]):
        """Tianshou's collector, noting each collect's finished episodes and steps as it returns"""

        def collect(self, *args: Any, **kwargs: Any) -> CollectStats:
            stats = super().collect(*args, **kwargs)
            recorder.add(stats.n_collected_steps, list(np.asarray(stats.returns, dtype=float).ravel()))
            return stats

    collector = RecordingCollector(algorithm, train_envs, VectorReplayBuffer(BUFFER_SIZE, len(train_envs)),
                                   exploration_noise=True)
    collects = int(np.ceil(total_timesteps / settings["collect_steps"]))
    recorder.start()
    algorithm.run_training(OnPolicyTrainerParams(
        training_collector=collector, test_collector=None, max_epochs=1,
        epoch_num_steps=collects * settings["collect_steps"], collection_step_num_env_steps=settings["collect_steps"],
        update_step_num_repetitions=1, batch_size=None, test_step_num_episodes=1, verbose=False, show_progress=False))
    recorder.close()
    torch.save({"model": algorithm.state_dict(), "obs_rms": train_envs.get_obs_rms()}, folder / "policy.pth")
    (folder / "config.json").write_text(json.dumps(dict(algo=algo, env=env_id, seed=seed, total_timesteps=total_timesteps,
                                                        gamma=GAMMA, hidden=HIDDEN, log_std_init=LOG_STD_INIT, **settings),
                                                   indent=1))
    return folder


class _ProgressRecorder:
    """``progress.csv`` rows as our runs write them, one per collect"""

    COLUMNS = ("time/iterations", "time/total_timesteps", "time/time_elapsed", "time/fps", "rollout/ep_rew_mean")

    def __init__(self, path: Path, collect_steps: int):
        self.file = open(path, "w", newline="")
        self.writer = csv.DictWriter(self.file, fieldnames=self.COLUMNS)
        self.writer.writeheader()
        self.returns: collections.deque[float] = collections.deque(maxlen=100)
        self.iterations = self.timesteps = 0
        self.started = time.time()

    def start(self) -> None:
        self.started = time.time()

    def add(self, steps: int, returns: list[float]) -> None:
        self.iterations += 1
        self.timesteps += int(steps)
        self.returns.extend(returns)
        elapsed = time.time() - self.started
        self.writer.writerow({"time/iterations": self.iterations, "time/total_timesteps": self.timesteps,
                              "time/time_elapsed": elapsed, "time/fps": int(self.timesteps / max(elapsed, 1e-9)),
                              "rollout/ep_rew_mean": float(np.mean(self.returns)) if self.returns else ""})
        self.file.flush()

    def close(self) -> None:
        self.file.close()


def evaluate(folder: Path, n_episodes: int, seed: int) -> tuple[list[float], list[int]]:
    """
    The final policy of a run, deterministic (the Gaussian's mean, clipped or squashed as in
    training), on ``n_episodes`` episodes of one fresh env seeded ``seed``, observations normalised
    by the run's frozen statistics; :return: the returns and lengths
    """
    _import_tianshou()
    import gymnasium as gym
    import torch
    from tianshou.data import Batch

    config = json.loads((folder / "config.json").read_text())
    algorithm = build(config["algo"], config["env"], config["total_timesteps"])
    state = torch.load(folder / "policy.pth", weights_only=False)
    algorithm.load_state_dict(state["model"])
    obs_rms = state["obs_rms"]
    policy = algorithm.policy
    policy.eval()
    env = gym.make(config["env"])
    returns, lengths = [], []
    for episode in range(n_episodes):
        observation, _ = env.reset(seed=seed if episode == 0 else None)
        total, length, done = 0.0, 0, False
        while not done:
            normalised = np.asarray(obs_rms.norm(observation))  # as VectorEnvNormObs does, frozen
            with torch.no_grad():
                result = policy(Batch(obs=normalised[None].astype(np.float32), info=Batch()))
            action = policy.map_action(result.act.cpu().numpy())[0]
            observation, reward, terminated, truncated, _ = env.step(action)
            total, length, done = total + float(reward), length + 1, terminated or truncated
        returns.append(total)
        lengths.append(length)
    env.close()
    return returns, lengths


def main(argv: list[str]) -> None:
    """``python -m sb3_pg.experiments.peers.tianshou_peer --algo tianshou_trpo --env Hopper-v5 --seed 0 -f FOLDER [-n STEPS]``"""
    parser = argparse.ArgumentParser(prog="python -m sb3_pg.experiments.peers.tianshou_peer", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", choices=PEER_ALGOS, required=True)
    parser.add_argument("--env", required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("-f", "--folder", type=Path, required=True)
    parser.add_argument("-n", "--n-timesteps", type=int, default=DEFAULT_TIMESTEPS)
    args = parser.parse_args(argv)
    folder = train(args.algo, args.env, args.seed, args.folder, args.n_timesteps)
    print(f"wrote {folder}")


if __name__ == "__main__":
    main(sys.argv[1:])
