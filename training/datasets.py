"""Expert datasets: Minari datasets of seeded suite episodes, and their plain ``.npz`` form.

:func:`generate_dataset` (``trav-env dataset``) rolls an agent out on episodes ``0 ..
N-1`` of a suite (episode ``i`` is the env's ``reset(seed=i)`` on the suite's terrains,
whatever the worker or backend) and records, per episode, the observations including the
first, the actions, rewards, terminations, truncations and the infos (one fixed structure
at reset and at every step, as Minari requires).

The run survives a kill at any moment. Episodes are recorded in *shards* of
``shard_size`` consecutive episodes, each written atomically into a work folder beside the
datasets (``<root>/.trav-env-partial/<id>/``) with a manifest of the settings; the same
command again skips the finished shards. At the end the shards are merged into one Minari
dataset (Minari's own writer, :func:`minari.create_dataset_from_buffers`, rather than
:func:`minari.combine_datasets`, which drops ``algorithm_name``, ``description`` and
``requirements``) in a staging folder that is then renamed into place: the dataset id is
never listed without loading. A run killed at any moment loses at most its shards in
flight, and the next run removes what the killed one left.

``<root>`` is Minari's: ``$MINARI_DATASETS_PATH``, else ``~/.minari/datasets``. The
``npz`` format writes ``<root>/<id>.npz`` with the same fields (episode ``k``'s arrays
under ``episode_<k>/``, the infos under ``episode_<k>/infos/<key>``, and the dataset's
metadata as JSON under ``metadata``); it needs no Minari (:func:`load_npz_dataset` reads
it).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import re
import shutil
import warnings
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass
from importlib.metadata import version
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from filelock import FileLock, Timeout
from numpy.typing import NDArray

from trav_env.baselines.agents import Agent
from trav_env.fileio import atomic_write, read_npz
from trav_env.suites import SPLITS, suite_episode
from trav_env.training.backends import check_backend, map_tasks
from trav_env.training.demonstrations import Demonstrations
from trav_env.training.extras import require
from trav_env.training.scoring import AgentSpec, EpisodeTask, Workspace, episode_config, parse_agent

__all__ = [
    "DATASET_FORMATS",
    "DatasetRequest",
    "datasets_root",
    "generate_dataset",
    "load_demonstrations",
    "load_npz_dataset",
]

#: Formats of :func:`generate_dataset`: Minari's two, and the plain archive.
DATASET_FORMATS = ("hdf5", "arrow", "npz")
#: Dataset ids: ``(namespace/)name-v<version>``, the namespace of at most two levels
#: ``a/b`` and of 2 or more characters, each level and the name of ASCII letters, digits,
#: ``_`` and ``-`` (no ``.``). Every id it accepts is a valid Minari id (Minari's rule
#: allows more: any depth, any word character).
_ID = re.compile(r"(?:(?P<namespace>[A-Za-z0-9_-]+(?:/[A-Za-z0-9_-]+)?)/)?[A-Za-z0-9_-]+-v\d+")
#: What :data:`_ID` accepts, in words (for its error message).
_ID_RULE = (
    "namespace/name-v<k>: an optional namespace of 2 or more characters (at most two "
    "levels a/b), then the name, each of ASCII letters, digits, '_' and '-' (no '.'), "
    "then -v and the version"
)
_PARTIAL, _STAGING = ".trav-env-partial", ".trav-env-staging"
_SIDECAR = "trav-env.json"  # the settings, beside Minari's files in the dataset's folder
#: Largest episode count of a dataset.
MAX_EPISODES = 10**7


def datasets_root() -> Path:
    """Minari's datasets folder: ``$MINARI_DATASETS_PATH``, else ``~/.minari/datasets``."""
    explicit = os.environ.get("MINARI_DATASETS_PATH")
    return Path(explicit).expanduser() if explicit else Path.home() / ".minari" / "datasets"


def _minari() -> Any:
    require("data", "a Minari dataset (--format hdf5 or arrow)")
    import minari  # the optional extra

    return minari


def check_minari_id(dataset_id: str) -> None:
    """ValueError unless the installed Minari parses ``dataset_id`` (its own rule, which
    :class:`DatasetRequest`'s is stricter than)."""
    from minari.dataset.minari_dataset import parse_dataset_id

    try:
        parse_dataset_id(dataset_id)
    except (TypeError, ValueError) as err:  # TypeError: Minari's parser on an id without -v<k>
        raise ValueError(f"dataset id {dataset_id!r} is refused by Minari: {err}") from None


@dataclass(frozen=True)
class DatasetRequest:
    """What a dataset holds: ``episodes`` episodes of ``agent`` on ``suite`` of ``env_id``.

    Attributes:
        dataset_id: Minari's ``namespace/name-v<k>``.
        env_id: ``TravNav-v1`` or ``TravTrack-v1``.
        agent: as ``trav-env evaluate`` names agents (``scvx``, ``ppo:PATH``, ...).
        episodes: episodes ``0 .. episodes-1`` of the suite.
        suite: a seed split.
        data_format: one of :data:`DATASET_FORMATS`.
        shard_size: episodes per shard (what a kill can lose per worker).
        ref_episodes: episodes of the random agent and of the SCvx expert averaged into
            ``ref_min_score`` and ``ref_max_score``.
        env_kwargs: env configuration keys (sorted pairs).
    """

    dataset_id: str
    env_id: str = "TravNav-v1"
    agent: str = "scvx"
    episodes: int = 100
    suite: str = "train"
    data_format: str = "hdf5"
    shard_size: int = 10
    ref_episodes: int = 20
    env_kwargs: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        match = _ID.fullmatch(self.dataset_id) if isinstance(self.dataset_id, str) else None
        namespace = None if match is None else match["namespace"]
        if match is None or (namespace is not None and len(namespace) < 2):
            raise ValueError(f"dataset id must be {_ID_RULE}; got {self.dataset_id!r}")
        if self.suite not in SPLITS:
            raise ValueError(f"unknown suite {self.suite!r}; suites are {list(SPLITS)}")
        if self.data_format not in DATASET_FORMATS:
            raise ValueError(
                f"unknown format {self.data_format!r}; formats are {list(DATASET_FORMATS)}"
            )
        for name, value, high in (
            ("episodes", self.episodes, MAX_EPISODES),
            ("shard_size", self.shard_size, 10**5),
            ("ref_episodes", self.ref_episodes, 10**4),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= high:
                raise ValueError(f"{name} must be an integer in [1, {high}], got {value!r}")
        parse_agent(self.agent)

    @property
    def spec(self) -> AgentSpec:
        return parse_agent(self.agent)

    def settings(self) -> dict[str, Any]:
        """What must match for a run to resume or a dataset to be reused (JSON)."""
        fields = asdict(self)
        fields["env_kwargs"] = dict(self.env_kwargs)
        fields["version"] = version("trav-env")
        return json.loads(json.dumps(fields, default=str))

    @property
    def shards(self) -> list[range]:
        """The episodes of each shard."""
        return [
            range(start, min(start + self.shard_size, self.episodes))
            for start in range(0, self.episodes, self.shard_size)
        ]


# ------------------------------------------------------------------------ recording


def _stack(items: Sequence[Any]) -> Any:
    """A list of equally structured values (dicts of arrays and scalars) as one structure of
    arrays stacked on a first axis."""
    first = items[0]
    if isinstance(first, Mapping):
        keys = list(first)
        for item in items:
            if list(item) != keys:
                raise ValueError(
                    f"infos changed structure within an episode: {sorted(item)} vs {keys}"
                )
        return {key: _stack([item[key] for item in items]) for key in keys}
    return np.asarray([np.asarray(item) for item in items])


def record_episode(agent: Agent, env: gym.Env, seed: int) -> dict[str, Any]:
    """One episode of ``agent`` from ``env.reset(seed=seed)``: ``observations`` (T+1, ...),
    ``actions`` (T, 2), ``rewards``, ``terminations``, ``truncations`` (T,), ``infos``
    (each key stacked over the reset and the T steps) and ``seed``."""
    observation, info = env.reset(seed=seed)
    agent.reset(env, info)
    observations, infos = [observation], [info]
    actions, rewards, terminations, truncations = [], [], [], []
    state, start, done = None, np.ones((1,), dtype=bool), False
    while not done:
        action, state = agent.predict(
            observation, state=state, episode_start=start, deterministic=True
        )
        start = np.zeros((1,), dtype=bool)
        observation, reward, terminated, truncated, info = env.step(action)
        observations.append(observation)
        actions.append(np.asarray(action, dtype=np.float32))
        rewards.append(float(reward))
        terminations.append(bool(terminated))
        truncations.append(bool(truncated))
        infos.append(info)
        done = terminated or truncated
    return {
        "seed": seed,
        "observations": _stack(observations),
        "actions": np.stack(actions),
        "rewards": np.asarray(rewards),
        "terminations": np.asarray(terminations),
        "truncations": np.asarray(truncations),
        "infos": _stack(infos),
    }


def _flatten(prefix: str, value: Any, out: dict[str, NDArray[Any]]) -> None:
    if isinstance(value, Mapping):
        for key, item in value.items():
            _flatten(f"{prefix}/{key}", item, out)
    else:
        out[prefix] = np.asarray(value)


def _unflatten(arrays: Mapping[str, NDArray[Any]], prefix: str) -> Any:
    """The structure :func:`_flatten` wrote under ``prefix`` (an array, or a dict)."""
    if prefix in arrays:
        return arrays[prefix]
    tree: dict[str, Any] = {}
    start = prefix + "/"
    for name in arrays:
        if name.startswith(start):
            key = name[len(start) :].split("/", 1)[0]
            if key not in tree:
                tree[key] = _unflatten(arrays, start + key)
    return tree


_EPISODE_FIELDS = ("observations", "actions", "rewards", "terminations", "truncations", "infos")


def _episode_arrays(index: int, episode: Mapping[str, Any], out: dict[str, NDArray[Any]]) -> None:
    out[f"episode_{index}/seed"] = np.asarray(episode["seed"])
    for name in _EPISODE_FIELDS:
        _flatten(f"episode_{index}/{name}", episode[name], out)


def _read_episodes(arrays: Mapping[str, NDArray[Any]], indices: Sequence[int]) -> list[dict]:
    episodes = []
    for index in indices:
        prefix = f"episode_{index}"
        if f"{prefix}/seed" not in arrays:
            raise ValueError(f"no episode {index}")
        episode = {"seed": int(arrays[f"{prefix}/seed"])}
        for name in _EPISODE_FIELDS:
            episode[name] = _unflatten(arrays, f"{prefix}/{name}")
        episodes.append(episode)
    return episodes


def _write_npz(path: Path, arrays: Mapping[str, NDArray[Any]]) -> None:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    data = buffer.getvalue()
    atomic_write(path, lambda handle: handle.write(data))


# ------------------------------------------------------------------------ tasks


@dataclass(frozen=True)
class _ShardTask:
    request: DatasetRequest
    shard: int
    folder: str


@dataclass(frozen=True)
class _ReferenceTask:
    request: DatasetRequest
    agent: str
    index: int


_WORKSPACE: Workspace | None = None


def _workspace() -> Workspace:
    global _WORKSPACE
    if _WORKSPACE is None:
        _WORKSPACE = Workspace()
    return _WORKSPACE


def _episode_env(
    request: DatasetRequest, spec: AgentSpec, index: int
) -> tuple[Agent, gym.Env, int]:
    """The agent, env and reset seed of episode ``index`` (as ``trav-env evaluate`` runs it)."""
    workspace = _workspace()
    agent, loaded = workspace.agent(spec)
    task = EpisodeTask(spec, request.env_id, request.suite, index, request.env_kwargs)
    config, seed = episode_config(task, loaded)
    env = workspace.env(request.env_id, config)
    if loaded is not None:
        loaded.check_env(env)
    if hasattr(agent, "seed"):
        agent.seed(index)
    return agent, env, seed


def _shard_path(folder: str | Path, shard: int) -> Path:
    return Path(folder) / f"shard-{shard:06d}.npz"


def _run_shard(task: _ShardTask) -> int:
    """Record the shard's episodes and write its file; returns its episode count."""
    episodes = task.request.shards[task.shard]
    arrays: dict[str, NDArray[Any]] = {}
    for index in episodes:
        agent, env, seed = _episode_env(task.request, task.request.spec, index)
        _episode_arrays(index, record_episode(agent, env, seed), arrays)
    _write_npz(_shard_path(task.folder, task.shard), arrays)
    return len(episodes)


def _reference_return(task: _ReferenceTask) -> float:
    agent, env, seed = _episode_env(task.request, parse_agent(task.agent), task.index)
    return float(np.sum(record_episode(agent, env, seed)["rewards"]))


# ------------------------------------------------------------------------ the run


@contextlib.contextmanager
def _locked(folder: Path, top: Path) -> Iterator[None]:
    """Hold ``folder/.lock``: one run per dataset id at a time. A run that recorded
    nothing there (refused, or stopped before its manifest) leaves no folder: ``folder``
    and the folders up to ``top`` are removed if they hold nothing else."""
    folder.mkdir(parents=True, exist_ok=True)
    lock = FileLock(str(folder / ".lock"), timeout=0)  # filelock: portable, no fcntl
    try:
        lock.acquire()
    except Timeout:
        raise ValueError(
            f"another `trav-env dataset` run is writing {str(folder)!r}; wait for it"
        ) from None
    try:
        yield
    finally:
        try:
            unused = {p.name for p in folder.iterdir()} <= {".lock"}
        except OSError:  # removed by the run (finished)
            unused = False
        if unused:
            (folder / ".lock").unlink(missing_ok=True)
        lock.release()
        if unused:
            _remove_empty(folder, top)


def _remove_empty(leaf: Path, top: Path) -> None:
    """Remove ``leaf`` and its parents up to ``top`` (included) while they are empty."""
    for parent in (leaf, *leaf.parents):
        if parent != top and top not in parent.parents:
            break
        try:
            parent.rmdir()  # only when empty
        except FileNotFoundError:
            continue
        except OSError:
            break


def _final_path(root: Path, request: DatasetRequest) -> Path:
    if request.data_format == "npz":
        return root / f"{request.dataset_id}.npz"
    return root / request.dataset_id


def _existing_settings(path: Path, request: DatasetRequest) -> dict[str, Any] | None:
    """The settings a finished dataset at ``path`` was made with (``None``: no dataset)."""
    if not path.exists():
        return None
    try:
        if request.data_format == "npz":
            meta = json.loads(str(read_npz(path, required=("metadata",))["metadata"]))
            return meta["trav_env"]
        return json.loads((path / _SIDECAR).read_text())
    except (OSError, ValueError, KeyError, TypeError):
        raise ValueError(
            f"dataset {request.dataset_id!r} exists at {str(path)!r} but was not written by "
            "`trav-env dataset` (or is damaged); choose another id or remove it"
        ) from None


def _check_manifest(folder: Path, request: DatasetRequest) -> None:
    """Write the run's manifest, or check an interrupted run's against ``request``."""
    manifest = folder / "manifest.json"
    settings = request.settings()
    if manifest.is_file():
        try:
            previous = json.loads(manifest.read_text())
        except (OSError, ValueError):
            previous = None
        if previous != settings:
            raise ValueError(
                f"an interrupted run of {request.dataset_id!r} with other settings is in "
                f"{str(folder)!r} ({_differences(previous, settings)}); rerun it with its "
                "settings, or remove that folder to start over"
            )
        return
    text = json.dumps(settings, indent=1, sort_keys=True).encode()
    atomic_write(manifest, lambda handle: handle.write(text))


def _differences(previous: Any, settings: Mapping[str, Any]) -> str:
    if not isinstance(previous, Mapping):
        return "unreadable manifest"
    keys = sorted(k for k in set(previous) | set(settings) if previous.get(k) != settings.get(k))
    return ", ".join(f"{k}: {previous.get(k)!r} -> {settings.get(k)!r}" for k in keys)


def _finished_shards(folder: Path, request: DatasetRequest) -> set[int]:
    """Shards already on disk; ValueError naming a damaged one (nothing is removed)."""
    done = set()
    for k, episodes in enumerate(request.shards):
        path = _shard_path(folder, k)
        if not path.exists():
            continue
        try:
            _read_episodes(read_npz(path), episodes)
        except ValueError as err:
            raise ValueError(
                f"shard {str(path)!r} of {request.dataset_id!r} is damaged ({err}); remove it "
                "and rerun to record its episodes again"
            ) from None
        done.add(k)
    return done


def generate_dataset(
    request: DatasetRequest,
    *,
    workers: int = 1,
    backend: str = "local",
    address: str | None = None,
    progress: bool = True,
    author: str | None = None,
) -> Path:
    """Record (or finish recording) ``request``'s dataset; returns its path (module doc).

    Raises:
        ValueError: a dataset of that id with other settings, an interrupted run of it with
            other settings, a damaged shard, an agent that cannot be made, a bad worker
            count or backend, Minari missing for a Minari format.
    """
    if request.data_format != "npz":
        _minari()
        check_minari_id(request.dataset_id)
    check_backend(backend, workers, address)
    suite_episode(request.suite, request.episodes - 1)
    root = datasets_root()
    final = _final_path(root, request)
    folder = root / _PARTIAL / request.dataset_id
    with _locked(folder, root / _PARTIAL):
        existing = _existing_settings(final, request)
        if existing is not None:
            if existing != request.settings():
                raise ValueError(
                    f"dataset {request.dataset_id!r} exists with other settings "
                    f"({_differences(existing, request.settings())}); choose another id"
                )
            _remove_work(root, folder, request)
            return final
        _episode_env(request, request.spec, 0)  # a bad agent or model fails before any work
        _check_manifest(folder, request)
        done = _finished_shards(folder, request)
        tasks = [
            _ShardTask(request, k, str(folder)) for k in range(len(request.shards)) if k not in done
        ]
        map_tasks(
            _run_shard,
            tasks,
            backend=backend,
            workers=workers,
            address=address,
            num_cpus=workers if backend == "ray" and address is None else None,
            chunk_size=1,
            progress=progress,
            description="shards",
        )
        scores = _reference_scores(request, folder, backend, workers, address, progress)
        episodes = []
        for k, shard in enumerate(request.shards):
            episodes += _read_episodes(read_npz(_shard_path(folder, k)), shard)
        if request.data_format == "npz":
            _write_npz_dataset(final, request, episodes, scores)
        else:
            _write_minari_dataset(root, final, request, episodes, scores, author)
        _remove_work(root, folder, request)
    return final


def _reference_scores(
    request: DatasetRequest,
    folder: Path,
    backend: str,
    workers: int,
    address: str | None,
    progress: bool,
) -> dict[str, float]:
    """``ref_min_score`` (random agent) and ``ref_max_score`` (SCvx expert): mean returns
    over the suite's first ``ref_episodes`` episodes, kept in the work folder once done."""
    path = folder / "reference_scores.json"
    if path.is_file():
        with contextlib.suppress(OSError, ValueError):
            scores = json.loads(path.read_text())
            if set(scores) == {"ref_min_score", "ref_max_score"}:
                return scores
    tasks = [
        _ReferenceTask(request, agent, i)
        for agent in ("random", "scvx")
        for i in range(request.ref_episodes)
    ]
    returns = map_tasks(
        _reference_return,
        tasks,
        backend=backend,
        workers=workers,
        address=address,
        num_cpus=workers if backend == "ray" and address is None else None,
        progress=progress,
        description="reference scores",
    )
    n = request.ref_episodes
    scores = {
        "ref_min_score": float(np.mean(returns[:n])),
        "ref_max_score": float(np.mean(returns[n:])),
    }
    text = json.dumps(scores).encode()
    atomic_write(path, lambda handle: handle.write(text))
    return scores


def _description(request: DatasetRequest) -> str:
    return (
        f"{request.episodes} episodes of the agent {request.agent!r} on {request.env_id}, "
        f"episodes 0..{request.episodes - 1} of the {request.suite!r} suite of trav-env "
        f"(episode i: reset(seed=i) with terrain_seeds={request.suite!r}); env config "
        f"{dict(request.env_kwargs)}."
    )


def _requirements() -> list[str]:
    return [f"trav-env=={version('trav-env')}"]


def _write_npz_dataset(
    path: Path, request: DatasetRequest, episodes: Sequence[Mapping[str, Any]], scores: Mapping
) -> None:
    arrays: dict[str, NDArray[Any]] = {}
    for index, episode in enumerate(episodes):
        _episode_arrays(index, episode, arrays)
    spec = _workspace_env(request).spec
    metadata = {
        "dataset_id": request.dataset_id,
        "total_episodes": len(episodes),
        "total_steps": int(sum(len(e["actions"]) for e in episodes)),
        "algorithm_name": request.agent,
        "description": _description(request),
        "requirements": _requirements(),
        "env_spec": spec.to_json() if spec is not None else None,
        **scores,
        "trav_env": request.settings(),
    }
    arrays["metadata"] = np.asarray(json.dumps(metadata))
    _write_npz(path, arrays)


def _workspace_env(request: DatasetRequest) -> gym.Env:
    _, env, _ = _episode_env(request, request.spec, 0)
    return env


@contextlib.contextmanager
def _datasets_path(path: Path) -> Iterator[None]:
    """Minari's datasets folder set to ``path`` for the block (Minari reads the variable)."""
    before = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(path)
    try:
        yield
    finally:
        if before is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = before


def _write_minari_dataset(
    root: Path,
    final: Path,
    request: DatasetRequest,
    episodes: Sequence[Mapping[str, Any]],
    scores: Mapping[str, float],
    author: str | None,
) -> None:
    """Write the dataset in a staging folder with Minari's writer, then rename it into
    place (atomic: the id is listed only once it loads)."""
    minari = _minari()
    from minari.data_collector import EpisodeBuffer

    env = _workspace_env(request)
    buffers = [
        EpisodeBuffer(
            id=k,
            seed=int(e["seed"]),
            observations=e["observations"],
            actions=e["actions"],
            rewards=list(e["rewards"]),
            terminations=list(e["terminations"]),
            truncations=list(e["truncations"]),
            infos=e["infos"],
        )
        for k, e in enumerate(episodes)
    ]
    staging = root / _STAGING / f"{request.dataset_id}-{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    with _datasets_path(staging), warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"`(code_permalink|author|author_email)`")
        minari.create_dataset_from_buffers(
            request.dataset_id,
            buffers,
            env=env.spec,
            eval_env=env.spec,
            algorithm_name=request.agent,
            author=author or "trav-env",
            code_permalink=None,
            ref_min_score=scores["ref_min_score"],
            ref_max_score=scores["ref_max_score"],
            description=_description(request),
            data_format=request.data_format,
            requirements=_requirements(),
        )
    built = staging / request.dataset_id
    text = json.dumps(request.settings(), indent=1, sort_keys=True)
    (built / _SIDECAR).write_text(text)
    namespace = request.dataset_id.split("/")[:-1]
    for depth in range(1, len(namespace) + 1):  # Minari's namespace metadata, if new here
        part = "/".join(namespace[:depth])
        source, target = staging / part / "namespace_metadata.json", root / part
        if source.is_file() and not (target / "namespace_metadata.json").is_file():
            target.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(source, target / "namespace_metadata.json")
    final.parent.mkdir(parents=True, exist_ok=True)
    os.rename(built, final)


def _remove_work(root: Path, folder: Path, request: DatasetRequest) -> None:
    """Remove the finished run's work folder and any staging folder of the id (a killed
    run's; the caller holds the id's lock), then the folders left empty."""
    staging = root / _STAGING
    for stale in staging.glob(f"{request.dataset_id}-*"):
        shutil.rmtree(stale, ignore_errors=True)
    shutil.rmtree(folder, ignore_errors=True)  # the lock file goes with it
    for top, leaf in ((root / _PARTIAL, folder), (staging, staging / request.dataset_id)):
        _remove_empty(leaf, top)


# ------------------------------------------------------------------------ reading


def load_npz_dataset(path: str | os.PathLike[str]) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """``(episodes, metadata)`` of a dataset written with ``--format npz``.

    Raises:
        FileNotFoundError: for a missing file.
        ValueError: naming the file, for anything that is not such a dataset.
    """
    arrays = read_npz(path, required=("metadata",))
    try:
        metadata = json.loads(str(arrays["metadata"]))
        episodes = _read_episodes(arrays, range(int(metadata["total_episodes"])))
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{path}: not a trav-env dataset ({err})") from None
    return episodes, metadata


def load_demonstrations(dataset: str, env: gym.Env) -> Demonstrations:
    """The transitions of a dataset (a Minari id, or the path of an ``.npz`` dataset) as
    :class:`Demonstrations` for behaviour cloning.

    Raises:
        ValueError: naming the dataset, when it cannot be loaded or was recorded with other
            observation and action spaces than ``env``'s.
    """
    if str(dataset).endswith(".npz"):
        episodes, _ = load_npz_dataset(dataset)
        observation_space = action_space = None
        chunks = [(e["observations"], e["actions"], e["rewards"]) for e in episodes]
    else:
        minari = _minari()
        try:
            data = minari.load_dataset(dataset)
        except (FileNotFoundError, ValueError) as err:
            raise ValueError(f"dataset {dataset!r}: cannot load it ({err})") from None
        observation_space, action_space = data.observation_space, data.action_space
        chunks = [(e.observations, e.actions, e.rewards) for e in data.iterate_episodes()]
    if observation_space is not None and (
        observation_space != env.observation_space or action_space != env.action_space
    ):
        raise ValueError(
            f"dataset {dataset!r} has observation space {observation_space} and action space "
            f"{action_space}; the env has {env.observation_space} and {env.action_space}"
        )
    if not chunks:
        raise ValueError(f"dataset {dataset!r} has no episodes")
    if isinstance(chunks[0][0], Mapping):
        raise ValueError(f"dataset {dataset!r} has dict observations (goal mode): not cloned")
    width = env.observation_space.shape
    if np.asarray(chunks[0][0]).shape[1:] != width:
        raise ValueError(
            f"dataset {dataset!r} has observations of shape {np.asarray(chunks[0][0]).shape[1:]}"
            f", the env {width}"
        )
    starts = []
    for _, actions, _ in chunks:
        first = np.zeros(len(actions), dtype=bool)
        first[0] = True
        starts.append(first)
    return Demonstrations(
        np.concatenate([np.asarray(o[: len(a)], dtype=np.float32) for o, a, _ in chunks]),
        np.concatenate([np.asarray(a, dtype=np.float32) for _, a, _ in chunks]),
        np.concatenate([np.asarray(r, dtype=np.float64) for *_, r in chunks]),
        np.concatenate(starts),
    )


def summarise_returns(episodes: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """Mean return and success rate of recorded episodes."""
    returns = [float(np.sum(e["rewards"])) for e in episodes]
    successes = [bool(np.asarray(e["infos"]["is_success"])[-1]) for e in episodes]
    return {
        "mean_return": float(np.mean(returns)) if returns else math.nan,
        "success_rate": float(np.mean(successes)) if successes else math.nan,
    }
