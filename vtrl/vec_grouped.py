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

import contextlib
import multiprocessing
import os
from typing import Any, Callable, Sequence

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import CloudpickleWrapper, VecEnv


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity, which containers and taskset narrow)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


class WorkerError(RuntimeError):
    """An env or the encoder failed in a grouped env worker; the message carries the worker's traceback."""


def _worker(remote, parent_remote, parent_pid: int, fns_wrapper, spec, threads: int) -> None:
    """A worker's loop. Every command is answered, a failure too (("error", traceback text)), so the trainer
    never waits on a worker that has died of an env's exception."""
    import traceback

    from vtdata.files import die_with_parent

    die_with_parent(parent_pid)
    parent_remote.close()
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv

    torch.set_num_threads(threads)
    venv = features = None

    def encode(obs, slots=None, starts=None) -> Any:
        if features is None:
            return obs
        if isinstance(obs, dict):
            obs = [{k: v[i] for k, v in obs.items()} for i in range(venv.num_envs)]
        return features.batch(list(obs), slots, starts)

    def answer(cmd: str, data) -> Any:
        if cmd == "step":
            obs, rewards, dones, infos = venv.step(data)
            ended = [i for i, info in enumerate(infos) if "terminal_observation" in info]
            if ended and features is not None:  # each ended episode's last frame, before its env's next begins
                for i, z in zip(ended, encode([infos[i]["terminal_observation"] for i in ended], ended)):
                    infos[i]["terminal_observation"] = z
            return encode(obs, None, [bool(d) for d in dones]), rewards, dones, infos, list(venv.reset_infos)
        if cmd == "reset":
            seeds, options = data
            venv._seeds = list(seeds)
            venv._options = list(options)
            obs = venv.reset()
            return encode(obs, None, [True] * venv.num_envs), list(venv.reset_infos)
        if cmd == "spaces":
            return venv.observation_space, venv.action_space, venv.num_envs
        if cmd == "get_attr":
            return venv.get_attr(*data)
        if cmd == "has_attr":
            return venv.has_attr(data)
        if cmd == "set_attr":
            return venv.set_attr(*data)
        if cmd == "env_method":
            name, args, kwargs, indices = data
            return venv.env_method(name, *args, indices=indices, **kwargs)
        if cmd == "env_is_wrapped":
            return venv.env_is_wrapped(*data)
        if cmd == "get_images":
            return venv.get_images()
        raise NotImplementedError(f"{cmd!r} is not a command of a grouped env worker")

    try:
        try:
            venv = DummyVecEnv(fns_wrapper.var)
            if spec is not None:
                from .encoded_env import make_features

                features = make_features(spec)
                features.check(venv.observation_space, "the training cells")
        except Exception:
            remote.send(("error", traceback.format_exc()))
            return
        while True:
            cmd, data = remote.recv()
            if cmd == "close":
                venv.close()
                remote.close()
                return
            try:
                remote.send(("ok", answer(cmd, data)))
            except Exception:
                remote.send(("error", traceback.format_exc()))
    except (KeyboardInterrupt, EOFError, BrokenPipeError):
        pass


class GroupedSubprocVecEnv(VecEnv):
    """A VecEnv of ``len(env_fns)`` envs in `workers` spawned processes (the envs split into contiguous groups,
    the first groups one env larger when they do not divide evenly). `spec`: make_features' arguments for the
    workers' encoder ((encoder_dir, proprio, hole_estimate, hole_memory)); None: the envs' own observations (the bare
    cells, for the benchmark, or envs that make their features themselves). `observation_space`: what the
    workers return (the encoder's Box; None: the envs' own space)."""

    def __init__(self, env_fns: Sequence[Callable[[], gym.Env]], workers: int, spec: tuple | None = None,
                 threads: int = 1, observation_space: gym.spaces.Space | None = None):
        n = len(env_fns)
        if not 1 <= workers <= n:
            raise ValueError(f"workers must be between 1 and the number of envs ({n}), got {workers!r}")
        self.groups = [[int(i) for i in g] for g in np.array_split(np.arange(n), workers)]
        ctx = multiprocessing.get_context("spawn")
        self.remotes, self.processes = [], []
        self.waiting = False
        self.closed = False
        self._sent: list[int] = []
        for group in self.groups:
            remote, work_remote = ctx.Pipe()
            fns = CloudpickleWrapper([env_fns[i] for i in group])
            process = ctx.Process(target=_worker, args=(work_remote, remote, os.getpid(), fns, spec, threads),
                                  daemon=True)
            process.start()
            work_remote.close()
            self.remotes.append(remote)
            self.processes.append(process)
        try:
            space, action_space, _ = self._ask([(w, "spaces", None) for w in range(len(self.groups))])[0]
        except BaseException:
            self.close()
            raise
        super().__init__(n, observation_space or space, action_space)
        self._dict_obs = isinstance(self.observation_space, gym.spaces.Dict)

    def _receive(self, workers: Sequence[int]) -> list:
        """Every listed worker's answer, all of them read before a failure is raised (so no answer is left in
        a pipe for the next command to read)."""
        answers, failures = [], []
        for w in workers:
            try:
                status, value = self.remotes[w].recv()
            except (EOFError, OSError):
                status, value = "error", f"worker {w} (pid {self.processes[w].pid}) ended without answering"
            answers.append(value)
            if status != "ok":
                failures.append(f"grouped env worker {w} (envs {self.groups[w][0]}-{self.groups[w][-1]}):\n{value}")
        if failures:
            raise WorkerError("\n".join(failures))
        return answers

    def _send(self, w: int, cmd: str, data: Any) -> None:
        with contextlib.suppress(BrokenPipeError, OSError):  # a dead worker: _receive says so (with its error)
            self.remotes[w].send((cmd, data))

    def _ask(self, requests: list[tuple[int, str, Any]]) -> list:
        for w, cmd, data in requests:
            self._send(w, cmd, data)
        return self._receive([w for w, _, _ in requests])

    # --- stepping
    def step_async(self, actions: np.ndarray) -> None:
        self._sent = list(range(len(self.groups)))
        self.waiting = True
        for w, group in enumerate(self.groups):
            self._send(w, "step", actions[group])

    def step_wait(self):
        try:
            results = self._receive(self._sent)
        finally:
            self.waiting = False
            self._sent = []
        obs, rewards, dones, infos, reset_infos = zip(*results)
        self.reset_infos = [info for group in reset_infos for info in group]
        return (self._stack(obs), np.concatenate(rewards), np.concatenate(dones),
                [info for group in infos for info in group])

    def reset(self):
        results = self._ask([(w, "reset", ([self._seeds[i] for i in group], [self._options[i] for i in group]))
                             for w, group in enumerate(self.groups)])
        obs, reset_infos = zip(*results)
        self.reset_infos = [info for group in reset_infos for info in group]
        self._reset_seeds()
        self._reset_options()
        return self._stack(obs)

    def get_images(self) -> list:
        return [image for group in self._ask([(w, "get_images", None) for w in range(len(self.groups))])
                for image in group]

    def has_attr(self, attr_name: str) -> bool:
        return all(self._ask([(w, "has_attr", attr_name) for w in range(len(self.groups))]))

    def _stack(self, parts):
        if self._dict_obs:
            return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        return np.concatenate(parts)

    # --- attributes and methods of the envs, by global index
    def _by_worker(self, indices) -> list[tuple[int, list[int], list[int]]]:
        """(worker, the indices inside its group, their positions in `indices`) for each worker concerned."""
        wanted = []
        for i in self._get_indices(indices):
            if not -self.num_envs <= int(i) < self.num_envs:
                raise IndexError(f"env index {i} out of range for {self.num_envs} envs")
            wanted.append(int(i) % self.num_envs)
        out = []
        for w, group in enumerate(self.groups):
            local = [(group.index(i), k) for k, i in enumerate(wanted) if i in group]
            if local:
                out.append((w, [a for a, _ in local], [b for _, b in local]))
        return out

    def _gather(self, cmd: str, make_data, indices) -> list:
        plan = self._by_worker(indices)
        answers = self._ask([(w, cmd, make_data(local)) for w, local, _ in plan])
        result: list = [None] * sum(len(local) for _, local, _ in plan)
        for (_, _, where), values in zip(plan, answers):
            for value, k in zip(values, where):
                result[k] = value
        return result

    def get_attr(self, attr_name: str, indices=None) -> list:
        return self._gather("get_attr", lambda local: (attr_name, local), indices)

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        self._ask([(w, "set_attr", (attr_name, value, local)) for w, local, _ in self._by_worker(indices)])

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list:
        return self._gather("env_method", lambda local: (method_name, method_args, method_kwargs, local), indices)

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return self._gather("env_is_wrapped", lambda local: (wrapper_class, local), indices)

    def close(self) -> None:
        """Ends the workers: each is asked to close its envs; one that does not answer within 10 s (or died)
        is terminated. Never waits on a dead worker."""
        if self.closed:
            return
        self.closed = True
        if self.waiting:  # a step whose answers were not read: read them now (or give up on that worker)
            for w in getattr(self, "_sent", []):
                with contextlib.suppress(EOFError, OSError):
                    if self.remotes[w].poll(10):
                        self.remotes[w].recv()
            self.waiting = False
        for remote in self.remotes:
            with contextlib.suppress(EOFError, BrokenPipeError, OSError):
                remote.send(("close", None))
        for process in self.processes:
            process.join(10)
            if process.is_alive():
                process.terminate()
                process.join(5)
        for remote in self.remotes:
            remote.close()
