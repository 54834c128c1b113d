"""Training envs in a few worker processes, each encoding its own envs' observations as one batch.

sb3's SubprocVecEnv runs one env per process, and each process encodes its one observation at a time (the
64 px model: about 1.6 ms an observation traced, against 0.7-1.0 in batches of 4-8, and 0.6 ms at the
machine's dense matrix rate: the rest is per-call overhead), and the trainer's own work (the policy, sb3's
buffers) waits on every env and every env on it, once per step of two envs. ``vec_env="grouped"`` runs
``workers`` processes (default: one per core) of ``envs / workers`` cells each: a worker steps its cells one
after another, as sb3's DummyVecEnv does, and encodes their observations (and terminal observations) as one
batch, so the batch amortizes the encoder's overhead, every core simulates, and the trainer's per-step work
is shared by all the envs.

Training with it (:func:`worker_acting`, as vt's TRPO does), the workers also act: each runs the whole rollout
of its envs with a copy of the policy (fixed during an on-policy rollout; its weights are sent at the start of
each), so the trainer no longer computes the policy and waits on the pipes once per step while the cores idle,
and the workers never wait for each other within a rollout. The action noise is drawn in the trainer as sb3
draws it, so the rollout is sb3's to float rounding; the update then runs on every core while the workers
wait. ``vt bench policy --envs 16 --vec-env grouped``: 0.73-0.77 of the bare cells in the same layout, against
0.63-0.68 with sb3's loop; with 2 envs 561 steps/s against 436 for sb3's SubprocVecEnv.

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
    state: dict[str, Any] = {"obs": None, "policy": None}  # the envs' last (encoded) observation; the actor

    def encode(obs, slots=None, starts=None) -> Any:
        if features is None:
            return obs
        if isinstance(obs, dict):
            obs = [{k: v[i] for k, v in obs.items()} for i in range(venv.num_envs)]
        return features.batch(list(obs), slots, starts)

    def step(actions):
        obs, rewards, dones, infos = venv.step(actions)
        ended = [i for i, info in enumerate(infos) if "terminal_observation" in info]
        if ended and features is not None:  # each ended episode's last frame, before its env's next begins
            for i, z in zip(ended, encode([infos[i]["terminal_observation"] for i in ended], ended)):
                infos[i]["terminal_observation"] = z
        state["obs"] = encode(obs, None, [bool(d) for d in dones])
        return state["obs"], rewards, dones, infos, list(venv.reset_infos)

    def answer(cmd: str, data) -> Any:
        if cmd == "step":
            return step(data)
        if cmd == "rollout":
            return _act_rollout(state, step, data)
        if cmd == "reset":
            seeds, options = data
            venv._seeds = list(seeds)
            venv._options = list(options)
            obs = venv.reset()
            state["obs"] = encode(obs, None, [True] * venv.num_envs)
            return state["obs"], list(venv.reset_infos)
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


def _act_rollout(state: dict, step: Callable, data: dict) -> dict:
    """A whole rollout of this worker's envs with its copy of the policy (``"rollout"``, see
    :func:`collect_rollouts_in_workers`): per step the policy's mean, value and log-probability for the last
    observations, the action mean + noise * std with the trainer's noise (so the draws are sb3's), the envs
    stepped with the clipped action, and the value of each time-limit terminal observation (sb3's bootstrap)."""
    import pickle

    import torch

    if data.get("policy") is not None:
        state["policy"] = pickle.loads(data["policy"])
        state["policy"].set_training_mode(False)
    policy = state["policy"]
    if policy is None:
        raise RuntimeError("a rollout in a grouped worker needs the policy: the first rollout sends it")
    with torch.no_grad():
        policy.load_state_dict({k: torch.from_numpy(v) for k, v in data["weights"].items()})
    noise, low, high = data["noise"], data["low"], data["high"]
    steps = len(noise)
    k = noise.shape[1]
    obs = np.empty((steps, *np.shape(state["obs"])), np.float32)
    actions = np.empty(noise.shape, np.float32)
    values = np.empty((steps, k), np.float32)
    log_probs = np.empty((steps, k), np.float32)
    rewards = np.empty((steps, k), np.float32)
    dones = np.empty((steps, k), bool)
    terminal_values = np.full((steps, k), np.nan, np.float32)
    infos, reset_infos = [], []
    with torch.no_grad():
        for t in range(steps):
            obs[t] = state["obs"]
            features = policy.extract_features(torch.as_tensor(obs[t]))
            latent_pi, latent_vf = policy.mlp_extractor(features)
            dist = policy._get_action_dist_from_latent(latent_pi)
            act = dist.distribution.loc + torch.from_numpy(noise[t]) * dist.distribution.scale  # Normal.rsample
            values[t] = policy.value_net(latent_vf).reshape(-1).numpy()
            log_probs[t] = dist.log_prob(act).numpy()
            actions[t] = act.numpy()
            _, r, d, info, reset_infos = step(np.clip(actions[t], low, high))
            rewards[t], dones[t] = r, d
            for i in np.flatnonzero(d):
                if info[i].get("terminal_observation") is not None and info[i].get("TimeLimit.truncated", False):
                    terminal = torch.as_tensor(np.asarray(info[i]["terminal_observation"], np.float32)[None])
                    terminal_values[t, i] = policy.predict_values(terminal)[0].item()
            infos.append(info)
        last_values = policy.predict_values(torch.as_tensor(np.asarray(state["obs"], np.float32))).reshape(-1)
    return {"obs": obs, "actions": actions, "values": values, "log_probs": log_probs, "rewards": rewards,
            "dones": dones, "infos": infos, "terminal_values": terminal_values, "new_obs": state["obs"],
            "last_values": last_values.numpy(), "reset_infos": reset_infos}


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

    def rollout(self, policy, noise: np.ndarray, low: np.ndarray, high: np.ndarray) -> dict:
        """One rollout of ``len(noise)`` steps of every env, acted in the workers by copies of `policy` (an sb3
        ActorCriticPolicy; its weights are sent each time, the policy itself the first time) with `noise`
        ((steps, num_envs, action dim), the standard normal draws of its actions): the workers' records joined
        along the envs (:func:`_act_rollout`)."""
        weights = {k: v.detach().cpu().numpy() for k, v in policy.state_dict().items()}
        token = (id(policy), tuple((k, v.shape) for k, v in weights.items()))
        whole = None
        if getattr(self, "_actor_token", None) != token:
            import cloudpickle

            whole = cloudpickle.dumps(policy)
        parts = self._ask([(w, "rollout", {"policy": whole, "weights": weights, "noise": noise[:, group],
                                           "low": low, "high": high})
                           for w, group in enumerate(self.groups)])
        self._actor_token = token
        out = {}
        for key in ("obs", "actions", "values", "log_probs", "rewards", "dones", "terminal_values"):
            out[key] = np.concatenate([p[key] for p in parts], axis=1)
        out["new_obs"] = np.concatenate([p["new_obs"] for p in parts])
        out["last_values"] = np.concatenate([p["last_values"] for p in parts])
        out["infos"] = [[info for p in parts for info in p["infos"][t]] for t in range(len(noise))]
        self.reset_infos = [info for p in parts for info in p["reset_infos"]]
        return out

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


def acts_in_workers(model, env) -> bool:
    """Whether `model`'s rollouts can be acted in `env`'s workers: a grouped env of Box observations and an
    sb3 ActorCriticPolicy with a diagonal Gaussian over Box actions, without state-dependent exploration."""
    from gymnasium import spaces
    from stable_baselines3.common.distributions import DiagGaussianDistribution
    from stable_baselines3.common.policies import ActorCriticPolicy

    policy = model.policy
    return (isinstance(env, GroupedSubprocVecEnv) and isinstance(env.observation_space, spaces.Box)
            and isinstance(model.action_space, spaces.Box) and type(policy) is ActorCriticPolicy
            and isinstance(policy.action_dist, DiagGaussianDistribution) and not model.use_sde
            and not policy.squash_output and policy.share_features_extractor and str(model.device) == "cpu")


def collect_rollouts_in_workers(model, env: GroupedSubprocVecEnv, callback, rollout_buffer,
                                n_rollout_steps: int) -> bool:
    """sb3's OnPolicyAlgorithm.collect_rollouts with the acting done in the grouped workers: each worker runs
    the whole rollout of its envs with a copy of the policy (fixed during a rollout: on-policy), so the trainer
    no longer computes the policy and waits on the pipes once per step while the cores idle. The action noise
    is drawn here, step by step, as sb3 draws it (torch's global generator, one (num_envs, action dim) draw a
    step), so the rollout is sb3's to float rounding (the policy runs on each worker's batch). The callbacks
    then see each step's locals in order, and the buffer, the time-limit bootstrap, the episode info buffer
    and the counters are filled as sb3 fills them. A callback that stops the rollout stops it after the
    workers have stepped it whole (those steps are not counted); the next rollout goes on from its end."""
    import torch

    model.policy.set_training_mode(False)
    rollout_buffer.reset()
    callback.on_rollout_start()
    shape = (env.num_envs, *model.action_space.shape)
    noise = np.stack([torch.empty(shape, dtype=torch.float32).normal_().numpy() for _ in range(n_rollout_steps)])
    low, high = model.action_space.low, model.action_space.high
    run = env.rollout(model.policy, noise, low, high)
    n_steps = 0
    new_obs = dones = None
    for t in range(n_rollout_steps):
        actions, rewards, dones, infos = run["actions"][t], run["rewards"][t].copy(), run["dones"][t], run["infos"][t]
        new_obs = run["obs"][t + 1] if t + 1 < n_rollout_steps else run["new_obs"]
        clipped_actions = np.clip(actions, low, high)
        values = torch.from_numpy(run["values"][t]).reshape(-1, 1)
        log_probs = torch.from_numpy(run["log_probs"][t])
        model.num_timesteps += env.num_envs
        callback.update_locals({"self": model, "env": env, "callback": callback, "rollout_buffer": rollout_buffer,
                                "n_rollout_steps": n_rollout_steps, "n_steps": n_steps, "actions": actions,
                                "clipped_actions": clipped_actions, "values": values, "log_probs": log_probs,
                                "new_obs": new_obs, "rewards": rewards, "dones": dones, "infos": infos})
        if not callback.on_step():  # the workers have stepped the whole rollout: the next one goes on from its end
            model._last_obs, model._last_episode_starts = run["new_obs"], run["dones"][-1]
            return False
        model._update_info_buffer(infos, dones)
        n_steps += 1
        for idx in np.flatnonzero(~np.isnan(run["terminal_values"][t])):
            rewards[idx] += model.gamma * torch.tensor([run["terminal_values"][t][idx]])  # sb3's float32 sum
        rollout_buffer.add(run["obs"][t], actions, rewards, model._last_episode_starts, values, log_probs)
        model._last_obs = new_obs
        model._last_episode_starts = dones
    values = torch.from_numpy(run["last_values"]).reshape(-1, 1)
    rollout_buffer.compute_returns_and_advantage(last_values=values, dones=dones)
    callback.update_locals({"values": values, "dones": dones, "new_obs": new_obs})
    callback.on_rollout_end()
    return True


def worker_acting(algorithm):
    """`algorithm` (an sb3 on-policy class: TRPO) whose rollouts are acted in a grouped env's workers where
    :func:`acts_in_workers` allows (else sb3's own loop)."""

    class WorkerActing(algorithm):
        def collect_rollouts(self, env, callback, rollout_buffer, n_rollout_steps):
            if acts_in_workers(self, env):
                return collect_rollouts_in_workers(self, env, callback, rollout_buffer, n_rollout_steps)
            return super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)

        def train(self) -> None:
            """The update, on every core when the workers act the rollouts: they wait for it (0.154 -> 0.12 s
            an update of 1,024 steps here with 2 threads instead of 1)."""
            import torch

            if not acts_in_workers(self, self.env):
                return super().train()
            threads = torch.get_num_threads()
            torch.set_num_threads(max(threads, usable_cores()))
            try:
                return super().train()
            finally:
                torch.set_num_threads(threads)

    WorkerActing.__name__ = WorkerActing.__qualname__ = f"WorkerActing{algorithm.__name__}"
    return WorkerActing
