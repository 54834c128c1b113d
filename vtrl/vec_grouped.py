"""Training envs in a few worker processes, each encoding its own envs' observations as one batch.

sb3's SubprocVecEnv runs one env per process, and each process encodes its one observation at a time (the
64 px model: about 1.6 ms an observation traced, against 0.7-1.0 in batches of 4-8, and 0.6 ms at the
machine's dense matrix rate: the rest is per-call overhead), and the trainer's own work (the policy, sb3's
buffers) waits on every env and every env on it, once per step of two envs. ``vec_env="grouped"`` runs
``workers`` processes (default: one per core) of ``envs / workers`` cells each: a worker steps its cells one
after another, as sb3's DummyVecEnv does, and encodes their observations (and terminal observations) as one
batch, so the batch amortizes the encoder's overhead, every core simulates, and the trainer's per-step work
is shared by all the envs.

z is the one-at-a-time z to float rounding (a batched convolution sums in another order: about 3e-6 of a z
of scale 7). A worker ends with the trainer (kill -9 included).
"""

from __future__ import annotations

import multiprocessing
import os
from typing import Any, Callable, Sequence

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import CloudpickleWrapper, VecEnv


def _worker(remote, parent_remote, parent_pid: int, fns_wrapper, spec, threads: int) -> None:
    from vtdata.files import die_with_parent

    die_with_parent(parent_pid)
    parent_remote.close()
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv

    torch.set_num_threads(threads)
    venv = DummyVecEnv(fns_wrapper.var)
    features = None
    if spec is not None:
        from .encoded_env import make_features

        features = make_features(spec)
        features.check(venv.observation_space, "the training cells")

    def encode(obs) -> Any:
        if features is None:
            return obs
        if isinstance(obs, dict):
            obs = [{k: v[i] for k, v in obs.items()} for i in range(venv.num_envs)]
        return features.batch(list(obs))

    try:
        while True:
            cmd, data = remote.recv()
            if cmd == "step":
                obs, rewards, dones, infos = venv.step(data)
                ended = [i for i, info in enumerate(infos) if "terminal_observation" in info]
                if ended and features is not None:
                    for i, z in zip(ended, encode([infos[i]["terminal_observation"] for i in ended])):
                        infos[i]["terminal_observation"] = z
                remote.send((encode(obs), rewards, dones, infos))
            elif cmd == "reset":
                seeds, options = data
                venv._seeds = list(seeds)
                venv._options = list(options)
                obs = venv.reset()
                remote.send((encode(obs), venv.reset_infos))
            elif cmd == "spaces":
                remote.send((venv.observation_space, venv.action_space, venv.num_envs))
            elif cmd == "get_attr":
                remote.send(venv.get_attr(*data))
            elif cmd == "set_attr":
                remote.send(venv.set_attr(*data))
            elif cmd == "env_method":
                name, args, kwargs, indices = data
                remote.send(venv.env_method(name, *args, indices=indices, **kwargs))
            elif cmd == "env_is_wrapped":
                remote.send(venv.env_is_wrapped(*data))
            elif cmd == "close":
                venv.close()
                remote.close()
                break
            else:
                raise NotImplementedError(f"{cmd!r} is not a command of a grouped env worker")
    except (KeyboardInterrupt, EOFError, BrokenPipeError):
        pass


class GroupedSubprocVecEnv(VecEnv):
    """A VecEnv of ``len(env_fns)`` envs in `workers` spawned processes (the envs split into contiguous groups,
    the first groups one env larger when they do not divide evenly). `spec`: make_features' arguments for the
    workers' encoder ((encoder_dir, proprio, hole_estimate)); None: the envs' own observations (the bare
    cells, for the benchmark, or envs that make their features themselves). `observation_space`: what the
    workers return (the encoder's Box; None: the envs' own space)."""

    def __init__(self, env_fns: Sequence[Callable[[], gym.Env]], workers: int, spec: tuple | None = None,
                 threads: int = 1, observation_space: gym.spaces.Space | None = None):
        n = len(env_fns)
        if not 1 <= workers <= n:
            raise ValueError(f"workers must be between 1 and the number of envs ({n}), got {workers!r}")
        self.groups = [list(g) for g in np.array_split(np.arange(n), workers)]
        ctx = multiprocessing.get_context("spawn")
        self.remotes, self.processes = [], []
        self.waiting = False
        self.closed = False
        for group in self.groups:
            remote, work_remote = ctx.Pipe()
            fns = CloudpickleWrapper([env_fns[i] for i in group])
            process = ctx.Process(target=_worker, args=(work_remote, remote, os.getpid(), fns, spec, threads),
                                  daemon=True)
            process.start()
            work_remote.close()
            self.remotes.append(remote)
            self.processes.append(process)
        self.remotes[0].send(("spaces", None))
        space, action_space, _ = self.remotes[0].recv()
        super().__init__(n, observation_space or space, action_space)
        self._dict_obs = isinstance(self.observation_space, gym.spaces.Dict)

    # --- stepping
    def step_async(self, actions: np.ndarray) -> None:
        for remote, group in zip(self.remotes, self.groups):
            remote.send(("step", actions[group]))
        self.waiting = True

    def step_wait(self):
        results = [remote.recv() for remote in self.remotes]
        self.waiting = False
        obs, rewards, dones, infos = zip(*results)
        return (self._stack(obs), np.concatenate(rewards), np.concatenate(dones),
                [info for group in infos for info in group])

    def reset(self):
        for remote, group in zip(self.remotes, self.groups):
            remote.send(("reset", ([self._seeds[i] for i in group], [self._options[i] for i in group])))
        results = [remote.recv() for remote in self.remotes]
        obs, reset_infos = zip(*results)
        self.reset_infos = [info for group in reset_infos for info in group]
        self._reset_seeds()
        self._reset_options()
        return self._stack(obs)

    def _stack(self, parts):
        if self._dict_obs:
            return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        return np.concatenate(parts)

    # --- attributes and methods of the envs, by global index
    def _by_worker(self, indices) -> list[tuple[int, list[int], list[int]]]:
        """(worker, the indices inside its group, their positions in `indices`) for each worker concerned."""
        wanted = list(self._get_indices(indices))
        out = []
        for w, group in enumerate(self.groups):
            local = [(group.index(i), k) for k, i in enumerate(wanted) if i in group]
            if local:
                out.append((w, [a for a, _ in local], [b for _, b in local]))
        return out

    def _gather(self, cmd: str, make_data, indices) -> list:
        plan = self._by_worker(indices)
        for w, local, _ in plan:
            self.remotes[w].send((cmd, make_data(local)))
        result: list = [None] * sum(len(local) for _, local, _ in plan)
        for w, local, where in plan:
            for value, k in zip(self.remotes[w].recv(), where):
                result[k] = value
        return result

    def get_attr(self, attr_name: str, indices=None) -> list:
        return self._gather("get_attr", lambda local: (attr_name, local), indices)

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        plan = self._by_worker(indices)
        for w, local, _ in plan:
            self.remotes[w].send(("set_attr", (attr_name, value, local)))
        for w, _, _ in plan:
            self.remotes[w].recv()

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list:
        return self._gather("env_method", lambda local: (method_name, method_args, method_kwargs, local), indices)

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return self._gather("env_is_wrapped", lambda local: (wrapper_class, local), indices)

    def close(self) -> None:
        if self.closed:
            return
        if self.waiting:
            for remote in self.remotes:
                remote.recv()
        for remote in self.remotes:
            remote.send(("close", None))
        for process in self.processes:
            process.join()
        self.closed = True
