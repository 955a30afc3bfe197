"""MNISTBandit-bsuite: bsuite's MNIST contextual bandit, as Gymnax writes it.

Each episode is one pull: reset shows a uniformly drawn training image, the agent names a
digit (10 actions) and gets +1 if that is the image's label, else -1. Every step is terminal
*and* truncated (``max_steps_in_episode = 1``); the successor observation is all zeros. The
state tracks ``regret += optimal_return - reward``.

Pixels, by default, carry Gymnax's loader bug: ``load_mnist`` parses the bytes as ``int8``, so
a byte ``b >= 128`` becomes ``b - 256`` and the observation is ``int8(b) / 255`` in
``[-128/255, 127/255]``. ``gymnax_int8_quirk=False`` gives the intended ``b / 255`` in ``[0, 1]``.

Data. The four standard IDX files (``train-images-idx3-ubyte``, ``train-labels-idx1-ubyte``,
``t10k-images-idx3-ubyte``, ``t10k-labels-idx1-ubyte``, each raw or ``.gz``) are read from
``data_dir``, else ``$EBO_BENCH_MNIST_DIR``, else ``~/.cache/ebo_bench/mnist``. Missing files
are downloaded there (``download=True``) from Gymnax's mirror (or torchvision's) and checked
against SHA-256 checksums published with tensorflow-datasets
(``tensorflow_datasets/url_checksums/mnist.txt``); without network this raises
``MNISTDataNotFoundError`` (a ``FileNotFoundError``) naming the folder and the files. Files
already in the folder are used as they are (so any IDX data set of the same layout, e.g.
Fashion-MNIST, works); only the training pair is read, as Gymnax uses only that.

State. Gymnax's ``EnvState`` is ``(correct_label, regret, time)`` and its reset returns the
image beside the state, so the image is not a function of the state. The port's state adds
``image_index`` (int32, the drawn training index) so that ``observe`` can render it: the
observation is that image while ``time == 0`` and zeros after the step.

Gymnax source: ``gymnax/environments/bsuite/mnist.py`` and ``gymnax/utils/load_mnist.py``
(1.0.1; 0.0.x has the same rules). Gymnax's ``fraction`` constructor option (use the first
``int(fraction * 60000)`` images) is a parameter here.
"""

from __future__ import annotations

import dataclasses
import functools
import gzip
import hashlib
import math
import os
import urllib.request
from pathlib import Path

import gymnasium as gym
import numpy as np

from envs.core import Task
from envs.random import BatchRandom

ENV_VAR = "EBO_BENCH_MNIST_DIR"
DEFAULT_DIR = Path("~/.cache/ebo_bench/mnist")
FILES = (
    "train-images-idx3-ubyte",
    "train-labels-idx1-ubyte",
    "t10k-images-idx3-ubyte",
    "t10k-labels-idx1-ubyte",
)
# Gymnax's mirror (the CVDF copy of yann.lecun.com/exdb/mnist), then torchvision's.
MIRRORS = (
    "https://storage.googleapis.com/cvdf-datasets/mnist/",
    "https://ossci-datasets.s3.amazonaws.com/mnist/",
)
# SHA-256 of the .gz files, as tensorflow-datasets publishes them (url_checksums/mnist.txt).
SHA256 = {
    "train-images-idx3-ubyte.gz": "440fcabf73cc546fa21475e81ea370265605f56be210a4024d2ca8f203523609",
    "train-labels-idx1-ubyte.gz": "3552534a0a558bbed6aed32b30c495cca23d567ec52cac8be1a0730e8010255c",
    "t10k-images-idx3-ubyte.gz": "8d422c7b0a1c1c79245a5bcf07fe86e33eeafee792b84584aec276f5a2dbc4e6",
    "t10k-labels-idx1-ubyte.gz": "f7ae60f92e00ec6debd23a6088c31dbd2371eca3ffa0defaefb259924204aec6",
}
DOWNLOAD_TIMEOUT_S = 30.0


class MNISTDataNotFoundError(FileNotFoundError):
    """The MNIST IDX files are not in the data folder and could not be downloaded."""


# --------------------------------------------------------------------------------------
# IDX files.


def read_idx(path: Path) -> np.ndarray:
    """An unsigned-byte IDX array (LeCun's format: 2 zero bytes, type 0x08, rank, big-endian
    uint32 sizes, data), read from a raw or gzip-compressed (``.gz``) file."""
    path = Path(path)
    data = gzip.decompress(path.read_bytes()) if path.suffix == ".gz" else path.read_bytes()
    if len(data) < 4 or data[0] != 0 or data[1] != 0 or data[2] != 0x08:
        raise ValueError(f"{path}: not an unsigned-byte IDX file (header {data[:4].hex()!r}, expected 000008..)")
    rank = data[3]
    shape = tuple(int(d) for d in np.frombuffer(data, ">u4", count=rank, offset=4)) if rank else ()
    start = 4 + 4 * rank
    if len(data) - start != math.prod(shape):
        raise ValueError(f"{path}: header says shape {shape} ({math.prod(shape)} bytes) but the file holds "
                         f"{len(data) - start} data bytes")
    return np.frombuffer(data, np.uint8, offset=start).reshape(shape)


def find_files(directory: Path) -> tuple[dict[str, Path], list[str]]:
    """Each standard file found in ``directory`` (raw preferred to ``.gz``), and those missing."""
    found, missing = {}, []
    for name in FILES:
        for candidate in (directory / name, directory / f"{name}.gz"):
            if candidate.is_file():
                found[name] = candidate
                break
        else:
            missing.append(name)
    return found, missing


@functools.lru_cache(maxsize=4)
def _load_pair(images_path: str, labels_path: str, stamp: tuple) -> tuple[np.ndarray, np.ndarray]:
    # ``stamp`` (mtimes and sizes) keys the cache, so replaced files are read again.
    images, labels = read_idx(Path(images_path)), read_idx(Path(labels_path))
    if images.ndim != 3 or labels.ndim != 1 or len(images) != len(labels) or len(labels) == 0:
        raise ValueError(f"{images_path}, {labels_path}: expected images (n, rows, cols) and n labels, got "
                         f"shapes {images.shape} and {labels.shape}")
    if labels.max() >= MNISTBandit.num_actions:
        raise ValueError(f"{labels_path}: labels must be 0..9, found {int(labels.max())}")
    images.flags.writeable = False
    labels.flags.writeable = False
    return images, labels


def load_training_set(directory: Path) -> tuple[np.ndarray, np.ndarray]:
    """The training images (uint8, (n, 28, 28)) and labels (uint8, (n,)) of ``directory``;
    cached, so many envs on one folder share one copy."""
    found, missing = find_files(directory)
    if missing:
        raise MNISTDataNotFoundError(missing_message(directory, missing))
    paths = (found[FILES[0]], found[FILES[1]])
    stamp = tuple((p.stat().st_mtime_ns, p.stat().st_size) for p in paths)
    return _load_pair(str(paths[0]), str(paths[1]), stamp)


def missing_message(directory: Path, missing: list[str], reason: str | None = None) -> str:
    message = (
        f"MNISTBandit-bsuite needs the four MNIST IDX files in {directory}: "
        + ", ".join(f"{name}(.gz)" for name in FILES)
        + f"; missing: {', '.join(missing)}. Put them there (raw or gzip-compressed), or point "
        f"data_dir=... or ${ENV_VAR} at a folder that has them."
    )
    return message if reason is None else f"{message} Downloading them failed: {reason}"


def download(directory: Path, names: list[str], mirrors: tuple[str, ...] | None = None,
             timeout: float = DOWNLOAD_TIMEOUT_S) -> None:
    """Fetch ``<name>.gz`` for each name into ``directory``, accepting a file only if its SHA-256
    is the published one. Raises ``OSError`` (the reasons, per mirror) if a file cannot be had."""
    mirrors = MIRRORS if mirrors is None else mirrors
    created = not directory.exists()
    directory.mkdir(parents=True, exist_ok=True)
    for name in names:
        filename = f"{name}.gz"
        reasons = []
        for base in mirrors:
            try:
                _fetch_verified(base + filename, directory / filename, SHA256[filename], timeout)
                break
            except OSError as error:
                reasons.append(f"{base + filename}: {error}")
        else:
            if created and not any(directory.iterdir()):
                directory.rmdir()  # leave no empty cache folder behind when offline
            raise OSError("; ".join(reasons))


def _fetch_verified(url: str, target: Path, sha256: str, timeout: float) -> None:
    partial = target.with_name(f"{target.name}.part{os.getpid()}")
    digest = hashlib.sha256()
    try:
        with urllib.request.urlopen(url, timeout=timeout) as response, partial.open("wb") as out:
            while chunk := response.read(1 << 20):
                digest.update(chunk)
                out.write(chunk)
        if digest.hexdigest() != sha256:
            raise OSError(f"SHA-256 mismatch: got {digest.hexdigest()}, expected {sha256}")
        os.replace(partial, target)
    finally:
        partial.unlink(missing_ok=True)


def data_directory(data_dir: str | os.PathLike | None) -> Path:
    """``data_dir``, else ``$EBO_BENCH_MNIST_DIR``, else ``~/.cache/ebo_bench/mnist``."""
    chosen = data_dir if data_dir is not None else os.environ.get(ENV_VAR) or DEFAULT_DIR
    return Path(chosen).expanduser()


def pixel_values(images: np.ndarray, gymnax_int8_quirk: bool) -> np.ndarray:
    """float32 observations of uint8 images: ``int8(b) / 255`` (Gymnax) or ``b / 255``.

    Computed as Gymnax's compiled code computes it: XLA turns the division by the constant 255
    into a product with ``float32(1 / 255)`` (gymnax 1.0.1 on jax 0.10 and 0.0.8 on jax 0.4.30
    alike), which differs from the correctly rounded quotient by one ulp for 126 of the 256 bytes.
    """
    values = (images.view(np.int8) if gymnax_int8_quirk else images).astype(np.float32)
    values *= np.float32(1 / 255)
    return values


# --------------------------------------------------------------------------------------
# The task.


@dataclasses.dataclass(frozen=True)
class Params:
    optimal_return: int = 1
    max_steps_in_episode: int = 1
    fraction: float = 1.0  # Gymnax's constructor option: use the first int(fraction * n) images
    data_dir: str | os.PathLike | None = None  # None: $EBO_BENCH_MNIST_DIR or ~/.cache/ebo_bench/mnist
    gymnax_int8_quirk: bool = True  # pixels int8(byte) / 255 as Gymnax; False: byte / 255
    download: bool = True  # fetch missing files (checksum-verified) into the data folder


@dataclasses.dataclass(frozen=True)
class State:
    correct_label: np.ndarray  # uint8 (n,)
    regret: np.ndarray  # float32 (n,)
    time: np.ndarray  # int32 (n,)
    image_index: np.ndarray  # int32 (n,): port-only, the training image shown (see module docstring)


class MNISTBandit(Task):
    gymnax_id = "MNISTBandit-bsuite"
    Params = Params
    State = State
    num_actions = 10
    observation_shape = (28, 28)

    def __init__(self, gymnax_compat: str = "1.0.1", **params):
        super().__init__(gymnax_compat, **params)
        p = self.params
        self.data_dir = data_directory(p.data_dir)
        _, missing = find_files(self.data_dir)
        if missing and p.download:
            try:
                download(self.data_dir, missing)
            except OSError as error:
                raise MNISTDataNotFoundError(missing_message(self.data_dir, missing, str(error))) from error
        images, labels = load_training_set(self.data_dir)
        self.num_data = int(p.fraction * len(labels))
        if self.num_data < 1:
            raise ValueError(f"{self.gymnax_id}: fraction={p.fraction!r} of {len(labels)} images leaves none; "
                             f"use a fraction of at least 1/{len(labels)}")
        self.images = images[: self.num_data]
        self.labels = labels[: self.num_data]
        self.observation_shape = tuple(images.shape[1:])
        self._quirk = bool(p.gymnax_int8_quirk)

    def check_params(self) -> None:
        super().check_params()
        p, name = self.params, self.gymnax_id
        if isinstance(p.optimal_return, bool) or not isinstance(p.optimal_return, (int, float, np.integer,
                                                                                   np.floating)) \
                or not math.isfinite(p.optimal_return):
            raise ValueError(f"{name}: optimal_return must be a finite number, got {p.optimal_return!r}")
        if isinstance(p.fraction, bool) or not isinstance(p.fraction, (int, float, np.integer, np.floating)) \
                or not 0 < p.fraction <= 1:
            raise ValueError(f"{name}: fraction must be a number in (0, 1], got {p.fraction!r}")
        if p.data_dir is not None and not isinstance(p.data_dir, (str, os.PathLike)):
            raise ValueError(f"{name}: data_dir must be a path (str or os.PathLike) or None, got {p.data_dir!r}")
        for flag in ("gymnax_int8_quirk", "download"):
            if not isinstance(getattr(p, flag), (bool, np.bool_)):
                raise ValueError(f"{name}: {flag} must be True or False, got {getattr(p, flag)!r}")

    def observation_space(self) -> gym.spaces.Box:
        every_byte = pixel_values(np.arange(256, dtype=np.uint8), self._quirk)
        return gym.spaces.Box(every_byte.min(), every_byte.max(), shape=self.observation_shape, dtype=np.float32)

    def reset(self, rng: BatchRandom) -> State:
        index = rng.integers(self.num_data).astype(np.int32)
        return State(
            correct_label=self.labels[index],
            regret=np.zeros(len(index), np.float32),
            time=np.zeros(len(index), np.int32),
            image_index=index,
        )

    def step(self, state: State, action: np.ndarray, noise: None) -> tuple[State, np.ndarray, np.ndarray]:
        reward = np.where(action == state.correct_label, np.float32(1), np.float32(-1))
        next_state = State(
            correct_label=state.correct_label,
            regret=state.regret + np.float32(self.params.optimal_return) - reward,
            time=state.time + np.int32(1),
            image_index=state.image_index,
        )
        # Every step is terminal: no long-term credit assignment.
        return next_state, reward, np.ones(len(action), bool)

    def observe(self, state: State) -> np.ndarray:
        shown = state.time == 0
        if shown.all():
            return pixel_values(self.images[state.image_index], self._quirk)
        obs = np.zeros((len(shown), *self.observation_shape), np.float32)
        rows = np.flatnonzero(shown)
        if len(rows):
            obs[rows] = pixel_values(self.images[state.image_index[rows]], self._quirk)
        return obs
