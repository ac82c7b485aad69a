"""ShardedNetCaptureVectorEnv: one batch of NetCapture-v0 envs split over worker processes.

``ShardedNetCaptureVectorEnv(num_envs=64, workers=4, **kwargs)`` is a Gymnasium ``VectorEnv``
with the interface of ``NetCaptureVectorEnv(num_envs=64, **kwargs)`` (the same spaces, autoreset
mode, seeding and info layout), whose envs are held by ``workers`` processes, each stepping a
``NetCaptureVectorEnv`` of about ``num_envs / workers`` of them: each call sends every worker
its slice of the actions (and seeds, and reset mask) and concatenates what they return.

Why: the batched env steps its whole batch in one process, on one core (numpy's small-array
work and LAPACK's banded solves do not thread), so a machine with more cores leaves them idle.
It is not a faster solver: every env does the same work as in one process, on more cores at
once.

The same results, bit for bit: a simulation's step does not depend on the rest of its batch
(``tests/test_physics_batch.py``) and each env draws its episodes from its own generator (env i
seeded with seed + i, i counted over the whole batch), so the observations, rewards, flags and
infos equal those of one ``NetCaptureVectorEnv`` (``tests/test_sharded_vec_env.py``). An info key
that only some workers return this step (``final_obs`` and ``final_info`` where only some of
their envs ended) is filled for the others as the one-process env fills its envs that did not
end: zeros, False masks, None.

Checks happen here, before any worker acts: the config when the env is built, the actions on
each step, so that a bad one changes nothing. An exception in a worker is raised here with the
worker named (one inside a worker's step, which checked actions do not cause, leaves the
workers a step apart: close the env). Ctrl-C is left to this process (the workers ignore
SIGINT), which decides when to stop; ``close`` ends the workers, and they end by themselves
when this process is gone.

Workers import gymnasium, numpy and this package (with ``forkserver`` or ``spawn`` they also
import the main module, as every multiprocessing child does). Each builds its own debris library
when it first resets (a second or two).
"""

from __future__ import annotations

import multiprocessing as mp
import pickle
import signal
import traceback
import warnings
from multiprocessing.connection import Connection
from typing import Any

import numpy as np
from gymnasium.error import ClosedEnvironmentError
from gymnasium.vector import AutoresetMode, VectorEnv

from netcapture_env.config import NetCaptureConfig
from netcapture_env.core import validate_actions
from netcapture_env.vector import (
    NetCaptureVectorEnv,
    batch_seeds,
    check_open,
    ended_before,
    reset_mask,
    set_up_batch,
)
from physics.params import check_int
from physics.solvers import UntestedStepWarning

__all__ = ["ShardedNetCaptureVectorEnv", "shard_sizes"]


def shard_sizes(num_envs: int, workers: int) -> list[int]:
    """Envs per worker: as even as possible, the first workers taking one more."""
    base, extra = divmod(num_envs, workers)
    return [base + (k < extra) for k in range(workers)]


def _portable(e: BaseException) -> BaseException:
    """The exception itself if it pickles, else a RuntimeError with its text; the worker's
    traceback rides along as ``worker_traceback``."""
    text = "".join(traceback.format_exception(type(e), e, e.__traceback__))
    try:
        pickle.dumps(e)
        out: BaseException = e
    except Exception:
        out = RuntimeError(f"{type(e).__name__}: {e}")
    out.worker_traceback = text  # type: ignore[attr-defined]
    return out


def _serve(
    remote: Connection,
    num_envs: int,
    config: NetCaptureConfig,
    render_mode: str | None,
    autoreset_mode: AutoresetMode = AutoresetMode.SAME_STEP,
) -> None:
    """A worker: one ``NetCaptureVectorEnv`` answering ``(command, data)`` on ``remote`` with
    ``("ok", result)`` or ``("error", exception)``, until ``close`` or until the parent is gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when to stop
    try:
        with warnings.catch_warnings():
            # The parent has warned of the config's step (set_up_batch): not once per worker.
            warnings.simplefilter("ignore", UntestedStepWarning)
            env = NetCaptureVectorEnv(
                num_envs=num_envs,
                config=config,
                render_mode=render_mode,
                autoreset_mode=autoreset_mode,
            )
    except Exception as e:
        remote.send(("error", _portable(e)))
        remote.close()
        return
    remote.send(("ok", None))
    while True:
        try:
            cmd, data = remote.recv()
        except EOFError:
            break
        try:
            if cmd == "step":
                out: Any = env.step(data)
            elif cmd == "reset":
                out = env.reset(seed=data[0], options=data[1])
            elif cmd == "render":
                out = env.render()
            elif cmd == "close":
                env.close()
                remote.send(("ok", None))
                break
            else:
                raise ValueError(f"unknown command {cmd!r}")
        except Exception as e:
            remote.send(("error", _portable(e)))
        else:
            remote.send(("ok", out))
    remote.close()


def _blank(proto: Any, n: int) -> Any:
    """What the one-process env holds for n envs that a key does not concern: zeros, False,
    None (object arrays), with ``proto``'s layout and dtype."""
    if isinstance(proto, dict):
        return {k: _blank(v, n) for k, v in proto.items()}
    a = np.asarray(proto)
    if a.dtype == object:
        return np.full((n, *a.shape[1:]), None, dtype=object)
    return np.zeros((n, *a.shape[1:]), dtype=a.dtype)


def merge_infos(parts: list[dict[str, Any]], sizes: list[int]) -> dict[str, Any]:
    """The workers' vector infos as one: each key's arrays concatenated in worker order, a key
    missing from a worker filled with ``_blank``; nested dicts alike."""
    keys: list[str] = []
    for p in parts:
        keys += [k for k in p if k not in keys]
    out: dict[str, Any] = {}
    for k in keys:
        proto = next(p[k] for p in parts if k in p)
        vals = [p[k] if k in p else _blank(proto, n) for p, n in zip(parts, sizes, strict=True)]
        if isinstance(proto, dict):
            out[k] = merge_infos(vals, sizes)
        else:
            out[k] = np.concatenate([np.asarray(v) for v in vals])
    return out


class ShardedNetCaptureVectorEnv(VectorEnv):
    """``num_envs`` NetCapture-v0 envs in ``workers`` processes (see the module docstring).

    Args:
        num_envs: envs in all, >= 1.
        workers: processes, in [1, num_envs]; worker k holds ``shard_sizes(...)[k]``
            consecutive envs.
        config: a ``NetCaptureConfig`` to start from; keyword arguments are its fields, as for
            ``NetCaptureVectorEnv``.
        render_mode: ``rgb_array`` (a frame per env) or ``human`` (env 0, drawn by worker 0).
        autoreset_mode: as ``NetCaptureVectorEnv``'s (default ``SAME_STEP``); each worker
            resets its own envs so.
        start_method: multiprocessing start method; None: ``forkserver`` where available, else
            ``spawn`` (forking a process that has started threads, torch's for one, can
            deadlock).
    """

    config: NetCaptureConfig
    autoreset_mode: AutoresetMode
    metadata: dict[str, Any] = dict(NetCaptureVectorEnv.metadata)  # noqa: RUF012

    def __init__(
        self,
        num_envs: int = 1,
        workers: int = 2,
        config: NetCaptureConfig | None = None,
        *,
        render_mode: str | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.SAME_STEP,
        start_method: str | None = None,
        **kwargs: Any,
    ):
        set_up_batch(self, num_envs, config, render_mode, kwargs, autoreset_mode)
        self._ended = np.zeros(num_envs, dtype=bool)  # as NetCaptureVectorEnv's
        check_int("workers", workers, 1)
        workers = int(workers)
        if workers > num_envs:
            raise ValueError(f"workers: must be at most num_envs = {num_envs}, got {workers}")
        methods = mp.get_all_start_methods()
        if start_method is None:
            start_method = "forkserver" if "forkserver" in methods else "spawn"
        elif start_method not in methods:
            raise ValueError(f"start_method: must be one of {methods}, got {start_method!r}")
        self.sizes = shard_sizes(num_envs, workers)
        self._bounds = np.cumsum([0, *self.sizes])
        self._remotes: list[Connection] = []
        self._procs: list[Any] = []
        self._closed_workers = False
        self._started = False  # whether every env has been reset once
        self._start_method = start_method
        self._starting = True  # a worker lost now is most often a script without a main guard
        ctx: Any = mp.get_context(start_method)
        try:
            for size in self.sizes:
                parent, child = ctx.Pipe()
                proc = ctx.Process(
                    target=_serve,
                    args=(child, size, self.config, self.render_mode, self.autoreset_mode),
                    daemon=True,
                )
                proc.start()
                child.close()
                self._remotes.append(parent)
                self._procs.append(proc)
            self._gather(range(workers))
        except BaseException:
            self._stop_workers()
            raise
        self._starting = False

    # --- plumbing ------------------------------------------------------------------------------
    def _slices(self) -> list[slice]:
        lo, hi = self._bounds[:-1], self._bounds[1:]
        return [slice(int(a), int(b)) for a, b in zip(lo, hi, strict=True)]

    def _recv(self, k: int) -> Any:
        try:
            status, data = self._remotes[k].recv()
        except EOFError:
            proc = self._procs[k]
            proc.join(timeout=1.0)  # its exit code, where it has one
            hint = ""
            if self._starting and self._start_method != "fork":
                # A script that makes the env at its top level makes it again in each worker,
                # which imports the main module; Python refuses that child's own workers.
                hint = (
                    f". With the {self._start_method!r} start method each worker imports the "
                    "main module: in a script, make the env under "
                    "'if __name__ == \"__main__\":' (Python's error above, if any, says so)"
                )
            raise RuntimeError(
                f"ShardedNetCaptureVectorEnv: worker {k} (pid {proc.pid}) ended "
                f"unexpectedly (exit code {proc.exitcode}){hint}"
            ) from None
        if status == "error":
            raise data from RuntimeError(
                f"in ShardedNetCaptureVectorEnv worker {k}:\n"
                f"{getattr(data, 'worker_traceback', '')}"
            )
        return data

    def _gather(self, workers: Any) -> list[Any]:
        """Every answer of ``workers`` (all are read, so that an error in one leaves no answer
        unread); the first error is raised."""
        out: list[Any] = []
        error: BaseException | None = None
        for k in workers:
            try:
                out.append(self._recv(k))
            except BaseException as e:
                error = error or e
                out.append(None)
        if error is not None:
            raise error
        return out

    def _send_all(self, cmd: str, data: list[Any]) -> list[Any]:
        if self._closed_workers:
            raise ClosedEnvironmentError("ShardedNetCaptureVectorEnv: its workers are stopped")
        for remote, d in zip(self._remotes, data, strict=True):
            remote.send((cmd, d))
        return self._gather(range(len(self._remotes)))

    # --- API -----------------------------------------------------------------------------------
    def reset(
        self,
        *,
        seed: int | list[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[Any, dict[str, Any]]:
        """Reset every env (or those of ``options["reset_mask"]``, a (B,) bool array); env i
        gets seed + i (i over the whole batch), a list seeds each env."""
        check_open(self, "reset")
        seeds = batch_seeds(self, seed)
        # Checked here, so that no worker resets when another would refuse.
        mask = reset_mask(options, self.num_envs, started=self._started)
        data = []
        for sl in self._slices():
            # Only what the workers read: the options checked above (and warned about) here.
            opts = None if mask is None else {"reset_mask": mask[sl]}
            data.append((seeds[sl], opts))
        answers = self._send_all("reset", data)
        self._started = True
        self._ended[np.ones(self.num_envs, dtype=bool) if mask is None else mask] = False
        obs = np.concatenate([a[0] for a in answers])
        return obs, merge_infos([a[1] for a in answers], self.sizes)

    def step(self, actions: Any) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict]:
        check_open(self, "step")
        a = validate_actions(actions, self.num_envs)  # before any worker steps
        ended_before(self, self.autoreset_mode)  # likewise
        answers = self._send_all("step", [a[sl] for sl in self._slices()])
        obs = np.concatenate([r[0] for r in answers])
        reward = np.concatenate([r[1] for r in answers])
        term = np.concatenate([r[2] for r in answers])
        trunc = np.concatenate([r[3] for r in answers])
        self._ended = term | trunc
        return obs, reward, term, trunc, merge_infos([r[4] for r in answers], self.sizes)

    def render(self) -> tuple[np.ndarray, ...] | None:
        """``rgb_array``: a tuple of (H, W, 3) uint8 frames, one per env; ``human``: env 0."""
        check_open(self, "render")
        if self.render_mode is None:
            return None
        if self.render_mode == "human":
            self._remotes[0].send(("render", None))
            self._gather([0])
            return None
        frames = self._send_all("render", [None] * len(self._remotes))
        return tuple(f for shard in frames for f in shard)

    def _stop_workers(self) -> None:
        if self._closed_workers:
            return
        self._closed_workers = True
        for remote in self._remotes:
            try:
                remote.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
        for remote in self._remotes:
            try:
                remote.recv()
            except (EOFError, OSError):
                pass
        for proc in self._procs:
            proc.join(timeout=10)
            if proc.is_alive():
                proc.terminate()
        for remote in self._remotes:
            remote.close()

    def close_extras(self, **kwargs: Any) -> None:
        self._stop_workers()

    def __del__(self) -> None:
        try:
            self._stop_workers()
        except Exception:
            pass
