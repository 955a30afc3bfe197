"""The task kernel and its two Gymnasium faces.

A task is written once, as a batched kernel over numpy arrays (see ``Task``). The state is a
frozen dataclass of arrays with a leading batch axis whose fields carry Gymnax's ``EnvState``
names, so a state recorded from Gymnax loads straight into the port. ``TaskEnv`` (a
``gymnasium.Env``, batch of one) and ``TaskVectorEnv`` (a natively batched
``gymnasium.vector.VectorEnv``) wrap any kernel; neither loops over the envs of a batch.

Gymnax's step, which both faces follow:

1. ``state', reward, terminated = step(state, action, noise)``; ``time`` counts transitions.
2. ``truncated = state'.time >= max_steps_in_episode`` (both flags can be True at once).
3. Same-step autoreset: where ``terminated | truncated`` the returned state and observation
   are the next episode's; the true successor observation is in ``info["final_obs"]``.

``gymnax_compat="0.0.x"`` reports the Gymnax 0.0.x flags instead: ``terminated`` is the old
``done`` (natural end *or* time limit) and ``truncated`` is always False, so an agent that
bootstraps on truncation treats time limits as terminal, as the paper's agents did. Tasks
whose rules changed between versions read ``self.gymnax_compat`` too.
"""

from __future__ import annotations

import abc
import ctypes
import dataclasses
import importlib
import os
import sys
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from envs.random import BatchRandom

GYMNAX_VERSIONS = ("1.0.1", "0.0.x")


def keep_freed_memory_for_reuse() -> bool:
    """Make glibc's malloc keep freed memory for reuse, once per process (Linux only).

    A batch of observations is megabytes (Pong: 15 MB at 1024 envs), and a training minibatch
    step allocates and frees tens of MB of activations. By default glibc serves such blocks with
    mmap and returns them to the OS when freed, so every step page-faults its arrays back in:
    measured here, that made Pong 4.5x and MNISTBandit 2.8x slower at batch 1024, and was half
    the CPU time of an ECPPO update (1.9M page faults, 4.3 s of system time per update). With
    mmap off for the heap's blocks and trimming deferred, freed blocks stay and are reused; only
    speed changes. Set ``EBO_BENCH_KEEP_MALLOC=1`` to leave the allocator alone. Returns whether
    the settings took (False where the C library is not glibc).
    """
    global _MALLOC_TUNED
    if _MALLOC_TUNED is not None:
        return _MALLOC_TUNED
    _MALLOC_TUNED = False
    if os.environ.get("EBO_BENCH_KEEP_MALLOC") == "1" or not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
        m_trim_threshold, m_top_pad, m_mmap_max = -1, -2, -4
        _MALLOC_TUNED = all(mallopt(option, value) for option, value in (
            (m_mmap_max, 0), (m_trim_threshold, 2**31 - 1), (m_top_pad, 64 << 20)))
    except (OSError, AttributeError):  # not glibc
        pass
    return _MALLOC_TUNED


_MALLOC_TUNED: bool | None = None


# --------------------------------------------------------------------------------------
# State helpers: pure functions over frozen dataclasses of batched arrays.


# Columns of at most this many bytes are copied rather than proven unshared: walking the owners
# of every array in reach costs more than copying a small column (CartPole at batch 64: 4 us of
# owner walks against five 256-byte copies).
SMALL_COLUMN_BYTES = 1 << 14


def replace_rows(state: Any, index: np.ndarray, rows: Any, in_place_unless_shared_with: tuple = ()) -> Any:
    """``state`` with its batch rows ``index`` taken from ``rows``.

    Columns are copied first. With ``in_place_unless_shared_with`` (the state ``state`` was
    stepped from, and the arrays already handed out: reward, flags, observation), a column
    larger than ``SMALL_COLUMN_BYTES`` whose memory belongs to none of them is a fresh array of
    the kernel's step and is written in place instead.
    """
    shared = None
    updates = {}
    for name, column in vars(state).items():
        if in_place_unless_shared_with and column.nbytes > SMALL_COLUMN_BYTES:
            if shared is None:
                shared = {_owner(a) for x in in_place_unless_shared_with for a in _arrays(x)}
            if _owner(column) in shared:
                column = column.copy()
        else:
            column = column.copy()
        column[index] = getattr(rows, name)
        updates[name] = column
    return type(state)(**updates)


def _owner(array: np.ndarray) -> int:
    """The id of the array that owns ``array``'s memory (views point to it through ``base``)."""
    while isinstance(array.base, np.ndarray):
        array = array.base
    return id(array)


def _arrays(x: Any) -> Any:
    return (x,) if isinstance(x, np.ndarray) else vars(x).values()


def take_rows(state: Any, index: np.ndarray) -> Any:
    """The batch rows ``index`` of ``state``."""
    return type(state)(**{name: column[index] for name, column in vars(state).items()})


# --------------------------------------------------------------------------------------
# The kernel.


class Task(abc.ABC):
    """A Gymnax task as a batched kernel. Subclasses set the class attributes and define
    ``reset``, ``step`` and ``observe`` (and ``sample_noise`` when the step is random).

    Constructor keyword arguments are the fields of ``Params`` (a dataclass whose defaults are
    Gymnax's) plus ``gymnax_compat``; anything else is a ``ValueError``.
    """

    gymnax_id: ClassVar[str]
    Params: ClassVar[type]
    State: ClassVar[type]
    num_actions: ClassVar[int]
    observation_shape: ClassVar[tuple[int, ...]]
    observation_dtype: ClassVar[type] = np.float32
    observation_low: ClassVar[float] = -np.inf
    observation_high: ClassVar[float] = np.inf
    # Every observation entry is 0 or 1 (grids of one-hot channels): agents may store them in a
    # byte without loss.
    binary_observation: ClassVar[bool] = False
    reward_dtype: ClassVar[type] = np.float32
    # True when neither reset nor step draws randomness (the seed changes nothing).
    deterministic: ClassVar[bool] = False

    def __init__(self, gymnax_compat: str = "1.0.1", **params: Any):
        if gymnax_compat not in GYMNAX_VERSIONS:
            raise ValueError(
                f"gymnax_compat={gymnax_compat!r} is not one of {GYMNAX_VERSIONS}"
            )
        valid = [f.name for f in dataclasses.fields(self.Params)]
        unknown = sorted(set(params) - set(valid))
        if unknown:
            raise ValueError(
                f"{self.gymnax_id}: unknown parameter(s) {unknown}; valid parameters are "
                f"{valid + ['gymnax_compat']}"
            )
        self.gymnax_compat = gymnax_compat
        for name, value in params.items():
            # NaN passes every range check (each comparison is False), and inf most of them.
            if isinstance(value, (float, np.floating)) and not np.isfinite(value):
                raise ValueError(f"{self.gymnax_id}: {name} must be a finite number, got {value!r}")
        self.params = self.Params(**params)
        self.check_params()

    # ---- to override ------------------------------------------------------------------

    def check_params(self) -> None:
        """Raise ``ValueError`` for a parameter outside its valid range."""
        steps = getattr(self.params, "max_steps_in_episode", 1)
        require_positive(self.gymnax_id, "max_steps_in_episode", steps)
        if not float(steps).is_integer():
            raise ValueError(f"{self.gymnax_id}: max_steps_in_episode must be a whole number of steps, got {steps!r}")

    @abc.abstractmethod
    def reset(self, rng: BatchRandom) -> Any:
        """Initial states for the ``rng.num_envs`` envs that ``rng`` covers."""

    def sample_noise(self, rng: BatchRandom) -> Any:
        """Every random draw one step needs, as a dataclass of arrays (None: deterministic).
        Tests inject Gymnax's own draws here."""
        return None

    @abc.abstractmethod
    def step(self, state: Any, action: np.ndarray, noise: Any) -> tuple[Any, np.ndarray, np.ndarray]:
        """``(next_state, reward, terminated)`` of one transition per env. Pure: never writes
        into ``state``'s arrays (an unchanged field may be passed through as the same array)."""

    @abc.abstractmethod
    def observe(self, state: Any) -> np.ndarray:
        """Observations, shape ``(batch, *observation_shape)``."""

    def on_autoreset(self, final_state: Any, reset_state: Any) -> Any:
        """What a reset state keeps from the episode that just ended (DeepSea's counters)."""
        return reset_state

    # ---- shared -----------------------------------------------------------------------

    @property
    def max_steps_in_episode(self) -> int:
        return int(self.params.max_steps_in_episode)

    def truncated(self, state: Any) -> np.ndarray:
        return np.asarray(state.time >= self.params.max_steps_in_episode)

    def flags(self, terminated: np.ndarray, truncated: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The (terminated, truncated) pair reported under the Gymnax semantics in force."""
        if self.gymnax_compat == "0.0.x":
            return terminated | truncated, np.zeros_like(truncated)
        return terminated, truncated

    def observation_space(self) -> gym.spaces.Box:
        return gym.spaces.Box(
            low=self.observation_low,
            high=self.observation_high,
            shape=self.observation_shape,
            dtype=self.observation_dtype,
        )

    def action_space(self) -> gym.spaces.Discrete:
        return gym.spaces.Discrete(self.num_actions)

    def check_actions(self, actions: Any, num_envs: int) -> np.ndarray:
        """Actions as an int64 array of shape ``(num_envs,)``, or a ``ValueError``."""
        array = np.asarray(actions)
        if array.shape != (num_envs,):
            raise ValueError(
                f"{self.gymnax_id}: actions must have shape ({num_envs},), got shape {array.shape}"
            )
        # int64 (the runner's and numpy's default integers) is checked without a copy or a
        # dtype lookup; any other integer type is converted first.
        checked = array if array.dtype == np.int64 else None
        if checked is None:
            if not np.issubdtype(array.dtype, np.integer):
                raise ValueError(
                    f"{self.gymnax_id}: actions must be integers in [0, {self.num_actions}), "
                    f"got dtype {array.dtype}"
                )
            # uint64 values past int64's range wrap to negatives here, and fail below.
            checked = array.astype(np.int64)
        # One comparison catches both ends: negatives wrap to huge unsigned values.
        bad = checked.view(np.uint64) >= self.num_actions
        if np.count_nonzero(bad):  # a third of ``bad.any()``'s cost at small batches
            where = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"{self.gymnax_id}: action {array[where]} (env {where}) is outside the action "
                f"space; valid actions are 0..{self.num_actions - 1}"
            )
        return checked

    def describe(self) -> dict[str, Any]:
        return {
            "id": f"ebo_bench/{self.gymnax_id}",
            "observation_shape": self.observation_shape,
            "observation_dtype": np.dtype(self.observation_dtype).name,
            "num_actions": self.num_actions,
            "max_steps_in_episode": self.max_steps_in_episode,
            "gymnax_compat": self.gymnax_compat,
        }


def require_positive(task_id: str, name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not value > 0:
        raise ValueError(f"{task_id}: {name} must be a positive number, got {value!r}")


def require_probability(task_id: str, name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not 0 <= value <= 1:
        raise ValueError(f"{task_id}: {name} must be a probability in [0, 1], got {value!r}")


def load_task(task: Task | type[Task] | str, kwargs: dict[str, Any]) -> Task:
    """A task instance from an instance, a class, or a ``"module:Class"`` path."""
    if isinstance(task, str):
        module, _, name = task.partition(":")
        task = getattr(importlib.import_module(module), name)
    if isinstance(task, type):
        return task(**kwargs)
    if kwargs:
        raise ValueError(f"parameters {sorted(kwargs)} given with an already built task")
    return task


def _seed_from(generator: np.random.Generator) -> int:
    return int(generator.integers(0, 2**63 - 1))


def _is_seed(value: Any) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, np.integer)) and 0 <= value < 2**64


def check_reset_seed(seed: Any, num_envs: int) -> int | list[int] | None:
    """``reset``'s ``seed`` as None, an int, or a list of ``num_envs`` ints, each in [0, 2**64);
    anything else is a ``ValueError`` that says so (not a TypeError from deep inside)."""
    if seed is None:
        return None
    if _is_seed(seed):
        return int(seed)
    if isinstance(seed, (list, tuple, np.ndarray)) and not isinstance(seed, str):
        seeds = list(seed)
        if len(seeds) == num_envs and all(_is_seed(s) for s in seeds):
            return [int(s) for s in seeds]
        bad = [s for s in seeds if not _is_seed(s)]
        if bad:
            raise ValueError(f"reset seed list: element {bad[0]!r} is not an integer in [0, 2**64)")
        raise ValueError(f"reset got {len(seeds)} seeds for {num_envs} envs; give one int or one per env")
    raise ValueError(f"reset seed must be None, an integer in [0, 2**64) or a list of {num_envs} of them, "
                     f"got {seed!r}")


def check_reset_options(options: Any) -> dict[str, Any]:
    """``reset``'s ``options`` as a dict (None: empty); only ``reset_mask`` is understood."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise ValueError(f"reset options must be a dict (e.g. {{'reset_mask': mask}}) or None, got {options!r}")
    unknown = sorted(map(str, set(options) - {"reset_mask"}))
    if unknown:
        raise ValueError(f"reset options {unknown} are not understood; the only option is 'reset_mask'")
    return options


_BIT_GENERATORS = ("PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64")


def _generator_from_state(state: Any) -> np.random.Generator:
    """A numpy ``Generator`` from ``{"bit_generator": name, "state": bit_generator.state}``."""
    name = state.get("bit_generator") if isinstance(state, dict) else None
    if name not in _BIT_GENERATORS or not isinstance(state.get("state"), dict):
        raise ValueError(f"np_random state must name one of {list(_BIT_GENERATORS)} and hold its state dict, "
                         f"got {state!r:.200}")
    bit_generator = getattr(np.random, name)()
    try:
        bit_generator.state = state["state"]
    except (TypeError, ValueError, KeyError) as error:
        raise ValueError(f"np_random state of {name} does not load: {error}") from None
    return np.random.Generator(bit_generator)


# --------------------------------------------------------------------------------------
# The two Gymnasium faces.


class TaskEnv(gym.Env):
    """One env of a task as a ``gymnasium.Env``. The episode ends on ``terminated`` or
    ``truncated`` (the time limit is part of the task, as in Gymnax); call ``reset`` then.

    Env 0 of a ``TaskVectorEnv`` reset with the same seed follows the same trajectory.
    ``step`` returns the reward as a Python ``float`` and the flags as Python ``bool`` (the
    vector env returns arrays of the task's dtypes).
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, task: Task | type[Task] | str, render_mode: str | None = None, **kwargs: Any):
        if render_mode is not None:
            raise ValueError(f"render_mode={render_mode!r}: no render modes are available")
        self.task = load_task(task, kwargs)
        self.observation_space = self.task.observation_space()
        self.action_space = self.task.action_space()
        self._random: BatchRandom | None = None
        self._state: Any = None
        self._ended = True

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None or self._random is None:
            self._random = BatchRandom(seed if seed is not None else _seed_from(self.np_random), 1)
        self._state = self.task.reset(self._random)
        self._ended = False
        return self.task.observe(self._state)[0], {}

    def step(self, action: Any):
        if self._state is None:
            raise RuntimeError(f"{self.task.gymnax_id}: call reset() before step()")
        if self._ended:
            raise RuntimeError(f"{self.task.gymnax_id}: the episode has ended; call reset()")
        if isinstance(action, np.ndarray) and action.shape != ():
            raise ValueError(f"{self.task.gymnax_id}: action must be a scalar, got shape {action.shape}")
        actions = self.task.check_actions(np.asarray(action).reshape(1), 1)
        noise = self.task.sample_noise(self._random)
        self._state, reward, terminated = self.task.step(self._state, actions, noise)
        truncated = self.task.truncated(self._state)
        terminated, truncated = self.task.flags(terminated, truncated)
        self._ended = bool(terminated[0] or truncated[0])
        obs = self.task.observe(self._state)[0]
        # Python scalars, as Gymnasium's own envs return them: SB3's checker rejects a numpy
        # float32 reward. float32 -> float is exact, so the value is env 0's of a batch.
        return obs, float(reward[0]), bool(terminated[0]), bool(truncated[0]), {}

    @property
    def state(self) -> Any:
        """The kernel state (batch of one)."""
        return self._state


class TaskVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` envs of a task stepped together as array operations.

    ``autoreset_mode``: ``SAME_STEP`` (default, as Gymnax: the step that ends an episode
    returns the next episode's first observation and puts the successor in
    ``info["final_obs"]``, an array of shape ``(num_envs, *obs_shape)`` whose rows are the
    successors where ``info["_final_obs"]`` is True and unspecified elsewhere),
    ``NEXT_STEP`` (Gymnasium's default: the step after the end resets, ignoring its action,
    with reward 0 and both flags False) or ``DISABLED`` (reset ended envs with
    ``reset(options={"reset_mask": mask})``).
    """

    def __init__(
        self,
        task: Task | type[Task] | str,
        num_envs: int = 1,
        autoreset_mode: AutoresetMode | str = AutoresetMode.SAME_STEP,
        render_mode: str | None = None,
        **kwargs: Any,
    ):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if render_mode is not None:
            raise ValueError(f"render_mode={render_mode!r}: no render modes are available")
        try:
            autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            valid = [m.value for m in AutoresetMode]
            raise ValueError(f"autoreset_mode={autoreset_mode!r} is not one of {valid}") from None
        self.task = load_task(task, kwargs)
        keep_freed_memory_for_reuse()
        self.num_envs = int(num_envs)
        self.autoreset_mode = autoreset_mode
        self.metadata = {"autoreset_mode": autoreset_mode, "render_modes": []}
        self.single_observation_space = self.task.observation_space()
        self.single_action_space = self.task.action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._random: BatchRandom | None = None
        self._state: Any = None
        self._ended = np.zeros(self.num_envs, dtype=bool)
        self._carries_over = type(self.task).on_autoreset is not Task.on_autoreset

    def _reset_rows(self, state: Any, index: np.ndarray) -> Any:
        fresh = self.task.reset(self._random.subset(index))
        if self._carries_over:
            fresh = self.task.on_autoreset(take_rows(state, index), fresh)
        return fresh

    @property
    def state(self) -> Any:
        """The kernel state, batched over the envs."""
        return self._state

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        """``seed``: an int, or a list of one int per env (env ``i`` then follows the stream of
        a single env seeded with ``seed[i]``)."""
        seed = check_reset_seed(seed, self.num_envs)
        options = check_reset_options(options)
        super().reset(seed=seed if not isinstance(seed, list) else seed[0])
        mask = options.get("reset_mask")
        if seed is not None or self._random is None:
            self._random = BatchRandom(seed if seed is not None else _seed_from(self.np_random), self.num_envs)
        if mask is None or self._state is None:
            self._state = self.task.reset(self._random)
            self._ended[:] = False
            return self.task.observe(self._state), {}
        mask = np.asarray(mask)
        if mask.shape != (self.num_envs,) or mask.dtype != np.bool_ or not mask.any():
            raise ValueError(
                f"options['reset_mask'] must be a bool array of shape ({self.num_envs},) with at "
                f"least one True, got {mask!r}"
            )
        index = np.flatnonzero(mask)
        self._state = replace_rows(self._state, index, self.task.reset(self._random.subset(index)))
        self._ended[index] = False
        return self.task.observe(self._state), {}

    # ---- state as data (checkpoints: arrays and plain values, never a pickled env) --------

    def get_state(self) -> dict[str, Any]:
        """Everything that decides this env's future, as numpy arrays and plain values (copies):
        the kernel state's fields, the per-env random keys and counters, which envs have ended,
        and Gymnasium's ``np_random`` (used when ``reset`` gets no seed). ``set_state`` on an env
        built with the same task and parameters continues exactly from here."""
        kernel = None if self._state is None else {name: np.array(column) for name, column in vars(self._state).items()}
        np_random = None
        if self._np_random is not None:
            bit_generator = self._np_random.bit_generator
            np_random = {"bit_generator": type(bit_generator).__name__, "state": bit_generator.state}
        return {"task": self.task.gymnax_id, "num_envs": self.num_envs, "kernel": kernel,
                "random": None if self._random is None else self._random.get_state(),
                "ended": self._ended.copy(), "np_random": np_random}

    def set_state(self, state: dict[str, Any]) -> None:
        """Continue from ``get_state()``'s dict; a ``ValueError`` names what does not fit this env."""
        expected = {"task", "num_envs", "kernel", "random", "ended", "np_random"}
        if not isinstance(state, dict) or set(state) != expected:
            got = sorted(state) if isinstance(state, dict) else type(state).__name__
            raise ValueError(f"env state must be a dict with keys {sorted(expected)}, got {got}")
        if state["task"] != self.task.gymnax_id or state["num_envs"] != self.num_envs:
            raise ValueError(f"env state is of {state['task']!r} with {state['num_envs']!r} envs; this env is "
                             f"{self.task.gymnax_id!r} with {self.num_envs}")
        kernel = None if state["kernel"] is None else self._kernel_state(state["kernel"])
        random = None if state["random"] is None else BatchRandom.from_state(state["random"], self.num_envs)
        ended = state["ended"]
        if not isinstance(ended, np.ndarray) or ended.dtype != np.bool_ or ended.shape != (self.num_envs,):
            raise ValueError(f"env state 'ended' must be a bool array of shape ({self.num_envs},), got {ended!r}")
        np_random = None if state["np_random"] is None else _generator_from_state(state["np_random"])
        self._state, self._random, self._ended, self._np_random = kernel, random, ended.copy(), np_random

    def _kernel_state(self, fields: Any) -> Any:
        """The task's ``State`` from a dict of arrays, each checked against a fresh reset's field."""
        reference = vars(self.task.reset(BatchRandom(0, self.num_envs)))
        if not isinstance(fields, dict) or set(fields) != set(reference):
            got = sorted(fields) if isinstance(fields, dict) else type(fields).__name__
            raise ValueError(f"{self.task.gymnax_id} kernel state must have fields {sorted(reference)}, got {got}")
        columns = {}
        for name, like in reference.items():
            column = fields[name]
            if not isinstance(column, np.ndarray) or column.dtype != like.dtype or column.shape != like.shape:
                raise ValueError(
                    f"{self.task.gymnax_id} kernel state field {name!r} must be a {like.dtype} array of shape "
                    f"{like.shape}, got {getattr(column, 'dtype', type(column).__name__)} "
                    f"{getattr(column, 'shape', '')}")
            columns[name] = column.copy()
        return self.task.State(**columns)

    def step(self, actions: Any):
        if self._state is None:
            raise RuntimeError(f"{self.task.gymnax_id}: call reset() before step()")
        task = self.task
        actions = task.check_actions(actions, self.num_envs)
        # The rows that ended, by ``nonzero`` on the flags: one call instead of ``any`` then
        # ``flatnonzero``, a tenth of the cost at small batches (measured: 0.2 us against 1.8 us).
        restart = self._ended.nonzero()[0]
        if len(restart) == 0:
            restart = None
        else:
            if self.autoreset_mode == AutoresetMode.DISABLED:
                raise ValueError(
                    f"envs {restart.tolist()} have ended and autoreset is "
                    "disabled; reset them with reset(options={'reset_mask': mask})"
                )
            # NEXT_STEP: these envs reset now; stepping their fresh state keeps step() valid
            # everywhere, and their outputs are overwritten below.
            fresh = self._reset_rows(self._state, restart)
            self._state = replace_rows(self._state, restart, fresh)

        noise = task.sample_noise(self._random)
        state, reward, terminated = task.step(self._state, actions, noise)
        truncated = task.truncated(state)
        obs = task.observe(state)
        done = terminated | truncated
        terminated, truncated = task.flags(terminated, truncated)
        info: dict[str, Any] = {}

        if restart is not None:
            state = replace_rows(state, restart, fresh, (self._state, reward, terminated, truncated, obs))
            obs[restart] = task.observe(fresh)
            reward[restart] = 0
            terminated[restart] = False
            truncated[restart] = False
            done[restart] = False

        ended = done.nonzero()[0] if self.autoreset_mode == AutoresetMode.SAME_STEP else ()
        if len(ended):
            # Only the ended rows of final_obs are meaningful, so only they are copied (a full
            # copy of a large batch, e.g. Pong's 15 MB at 1024 envs, would dominate the step).
            final_obs = np.empty_like(obs)
            final_obs[ended] = obs[ended]
            info["final_obs"] = final_obs
            info["_final_obs"] = done
            fresh = self._reset_rows(state, ended)
            state = replace_rows(state, ended, fresh, (self._state, reward, terminated, truncated, obs))
            obs[ended] = task.observe(fresh)
            self._ended[:] = False
        else:
            self._ended = done
        self._state = state
        return obs, reward, terminated, truncated, info
