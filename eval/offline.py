"""Offline (open-loop) policy evaluation on held-out episodes.

A policy predicts an action chunk (H, 56) from each evaluated frame; it is compared with the
recorded chunk. Errors per component and per horizon step use the project's one error function
(`dexroam_train.eval.action_errors.component_errors`: arms/torso in mm and degrees, hands and
head in rad, base in mm and degrees). Two views of the relative components:

- `compose=False`: the per-step relative actions themselves (dT_k, per-step base motion);
- `compose=True` (default here): both chunks turned into targets relative to the chunk start,
  ActionDecoder-style (T_0^-1 T_{k+1} = dT_0 ... dT_k; the integrated planar base path), so
  the error at step k is the drift of the commanded trajectory after k + 1 steps.
  Distances and angles do not depend on the start pose T_0, so no state is needed.

`chunk_errors` is the plain function on arrays; `evaluate_checkpoint` wraps it around a
LeRobot-layout `pretrained_model/` directory and a LeRobot dataset.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from dexroam_train.core import layout
from dexroam_train.core.action_space import ActionSpace
from dexroam_train.core.split_record import SPLIT_FILE, SplitRecord, read_split
from dexroam_train.eval.plotting import pyplot, save_figure
from dexroam_train.eval.action_errors import METRIC_UNITS, component_errors


def trajectory_view(chunks: np.ndarray, action_mode: ActionSpace | str = "relative") -> np.ndarray:
    """(N, H, 56) chunks -> (N, H, 56) trajectories relative to the chunk start
    (`ActionSpace.trajectory_view`)."""
    return ActionSpace.parse(action_mode, where="trajectory_view(action_mode)").trajectory_view(
        chunks
    )


def chunk_errors(
    pred: np.ndarray,
    target: np.ndarray,
    is_pad: np.ndarray | None = None,
    compose: bool = True,
    action_mode: ActionSpace | str = "relative",
) -> dict[str, np.ndarray]:
    """Per-component errors per horizon step: {metric: (H,)} means over the N chunks.

    pred, target: (N, H, 56) unnormalized chunks; is_pad: (N, H) True where the recorded chunk
    ran past the episode end (excluded). Metric names: `<component>.pos_mm|rot_deg|joint_rad`."""
    pred = np.asarray(pred, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if pred.ndim != 3 or pred.shape != target.shape or pred.shape[-1] != layout.ACTION_DIM:
        raise ValueError(
            f"pred {pred.shape} and target {target.shape} must both be (N, H, {layout.ACTION_DIM})"
        )
    if compose:
        pred, target = trajectory_view(pred, action_mode), trajectory_view(target, action_mode)
    return component_errors(pred, target, is_pad, per_horizon_step=True)


def summarize_errors(per_step: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """{metric: {"mean": over steps, "first": step 0, "last": step H-1, "unit": ...}}."""
    return {
        k: {
            "mean": float(v.mean()),
            "first": float(v[0]),
            "last": float(v[-1]),
            "unit": METRIC_UNITS.get(k, ""),
        }
        for k, v in per_step.items()
    }


def format_table(per_step: dict[str, np.ndarray], steps: Sequence[int] | None = None) -> str:
    """Markdown: one row per metric, columns = selected horizon steps (1-based) and the mean."""
    h = len(next(iter(per_step.values())))
    steps = list(steps) if steps is not None else sorted({1, min(4, h), min(8, h), min(16, h), h})
    lines = [
        "| metric | unit | " + " | ".join(f"step {s}" for s in steps) + " | mean |",
        "|---|---|" + "---|" * (len(steps) + 1),
    ]
    for k, v in per_step.items():
        vals = " | ".join(f"{v[s - 1]:.3f}" for s in steps)
        lines.append(f"| {k} | {METRIC_UNITS.get(k, '')} | {vals} | {v.mean():.3f} |")
    return "\n".join(lines)


def plot_trajectories(
    pred: np.ndarray,
    recorded: np.ndarray,
    path: str | Path,
    dims: Sequence[str] | None = None,
    title: str = "",
    starts: Sequence[int] | None = None,
) -> Path:
    """Predicted (one chunk per evaluated frame, thin lines from each start) against the recorded
    action sequence for a few action dimensions of one episode.

    pred: (N, H, 56) chunks predicted at frames `starts` (default: evenly spread over the
    episode); recorded: (T, 56) actions of the episode."""
    plt = pyplot()
    names = layout.action_names()
    dims = (
        list(dims)
        if dims is not None
        else [
            "arm_left.x",
            "arm_right.x",
            "torso.z",
            "hand_right.index_joint1",
            "head.yaw",
            "base.dx",
        ]
    )
    idx = [names.index(d) for d in dims]
    pred = np.asarray(pred)
    recorded = np.asarray(recorded)
    if starts is None:
        starts = np.linspace(0, max(len(recorded) - 1, 0), len(pred)).round().astype(int)
    if len(starts) != len(pred):
        raise ValueError(f"{len(pred)} chunks but {len(starts)} start frames")
    fig, axes = plt.subplots(len(idx), 1, figsize=(9, 1.8 * len(idx)), sharex=True, squeeze=False)
    for ax, d, name in zip(axes[:, 0], idx, dims):
        ax.plot(np.arange(len(recorded)), recorded[:, d], color="k", lw=1.2, label="recorded")
        for i, s in enumerate(starts):
            steps = np.arange(s, s + pred.shape[1])
            ax.plot(
                steps,
                pred[i, :, d],
                color="tab:red",
                lw=0.8,
                alpha=0.7,
                label="predicted" if i == 0 else None,
            )
        unit = layout.action_dim_unit(name)
        ax.set_ylabel(f"{name} ({unit})" if unit else name, fontsize=8)
    axes[0, 0].legend(fontsize=8, loc="upper right")
    axes[-1, 0].set_xlabel("frame")
    if title:
        axes[0, 0].set_title(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)


# --------------------------------------------------------------------------- checkpoints
def pretrained_dir(checkpoint: str | Path) -> Path:
    """The directory holding config.json: the given one or its `pretrained_model/`."""
    directory = Path(checkpoint).expanduser()
    for cand in (directory, directory / "pretrained_model"):
        if (cand / "config.json").is_file():
            return cand
    raise FileNotFoundError(f"{checkpoint}: no config.json (expected a pretrained_model/ dir)")


def held_out_episodes(checkpoint: str | Path, dataset: str | Path) -> list[int]:
    """The robot validation episodes the training run held out, inside `dataset`: read from the
    split record the trainer saved with the checkpoint (`dexroam_split.json`)."""
    record = _split_of(checkpoint)
    episodes = record.held_out(dataset)
    if not episodes:
        raise ValueError(
            f"{pretrained_dir(checkpoint) / SPLIT_FILE}: the run held out no episodes of "
            f"{Path(dataset).expanduser().resolve()} (its datasets: {list(record.datasets)}); "
            "pass episodes=[...] or episodes=all"
        )
    return episodes


def _split_of(checkpoint: str | Path) -> SplitRecord:
    directory = pretrained_dir(checkpoint)
    record = read_split(directory)
    if record is None:
        raise FileNotFoundError(
            f"{directory / SPLIT_FILE}: no split record (a checkpoint not written by "
            "dexroam-train, e.g. stock lerobot-train): pass episodes=[...] or episodes=all"
        )
    return record


def select_episodes(
    checkpoint: str | Path,
    dataset: str | Path,
    episodes: Sequence[int] | str,
    source_of: dict[int, str],
    sources: Sequence[str],
) -> tuple[list[int], str, list[int] | None]:
    """(episodes to evaluate, how they were chosen, those the weights were trained on or None when
    the checkpoint has no split record). episodes: "val" (the run's held-out episodes, the
    default), "all" (every episode of `sources`) or explicit indices."""
    if isinstance(episodes, str):
        if episodes == "val":
            chosen, how = held_out_episodes(checkpoint, dataset), "held out by the training run"
        elif episodes == "all":
            chosen = [index for index, source in source_of.items() if source in sources]
            how = f"every episode of sources {list(sources)}"
        else:
            raise ValueError(
                f"episodes={episodes!r}: expected val (the run's held-out episodes), all, or a "
                "list of indices"
            )
    else:
        chosen, how = sorted(int(e) for e in episodes), "given"
        unknown = sorted(set(chosen) - set(source_of))
        if unknown:
            raise ValueError(f"episodes={unknown}: not in {dataset} (it has {len(source_of)})")
    record = read_split(pretrained_dir(checkpoint))
    trained = None if record is None else sorted(set(chosen) & set(record.trained_on(dataset)))
    return chosen, how, trained


def evaluate_checkpoint(
    checkpoint: str | Path,
    dataset: str | Path,
    episodes: Sequence[int] | str = "val",
    sources: Sequence[str] = ("robot",),
    horizon: int | None = None,
    stride: int = 8,
    batch_size: int = 8,
    compose: bool = True,
    action_mode: str | None = None,
    seed: int = 0,
    device: str = "cpu",
    plot_dir: str | Path | None = None,
    max_plots: int = 2,
) -> dict:
    """Predict a chunk every `stride` frames of the held-out episodes and compare with the
    recorded chunks. episodes: "val" (the default: the episodes the training run held out, read
    from the split record saved with the checkpoint), "all" (every episode of `sources`) or
    indices; the result names them and which of them the weights were trained on. The policy is
    loaded by the runtime (`dexroam_train.policies.runtime.load_policy`: an export bundle or a
    `pretrained_model/` checkpoint), so what is evaluated is what a robot runs. action_mode: None
    takes the policy's recorded mode (config.json's `action_mode` field); a value that
    contradicts it is refused. The dataset must record the same mode.
    Returns {"per_step": {metric: (H,)}, "summary": ..., "frames": n,
    "episodes": [...], "plots": [...]}."""
    from dexroam_train.core.dataset_meta import DexroamDatasetMetadata
    from dexroam_train.policies.runtime import load_policy

    deployed = load_policy(pretrained_dir(checkpoint), device=device, action_mode=action_mode)
    space = ActionSpace(deployed.action_mode)
    horizon = _horizon(horizon, int(deployed.horizon))  # the policy's chunk_size (config.json)
    root = Path(dataset)
    _check_same_mode(root, space)
    # untagged datasets (not converted by this project) are robot data, as the public release
    source_of = {
        e.index: e.source for e in DexroamDatasetMetadata(root, default_source="robot").episodes
    }
    episodes, chosen_how, trained_on = select_episodes(
        checkpoint, root, episodes, source_of, sources
    )
    if not episodes:
        raise ValueError(f"{root}: no episodes of sources {list(sources)} to evaluate")
    ds = _chunk_dataset(root, episodes, horizon)
    frame_col = np.asarray(ds.hf_dataset["frame_index"]).reshape(-1)
    picks = np.flatnonzero(frame_col % stride == 0)
    pred, target, pad, ep_of_pick = _predict_chunks(
        deployed, ds, picks, source_of, horizon, batch_size, seed
    )
    per_step = chunk_errors(pred, target, pad, compose=compose, action_mode=space)
    plots = []
    if plot_dir is not None:
        plots = _plot_episodes(ds, pred, ep_of_pick, frame_col[picks], Path(plot_dir), max_plots)
    return {
        "per_step": per_step,
        "summary": summarize_errors(per_step),
        "frames": len(pred),
        "episodes": [int(e) for e in episodes],
        "episodes_chosen": chosen_how,
        "episodes_trained_on": trained_on,
        "horizon": horizon,
        "plots": plots,
        "action_mode": space.mode,
        "pred": pred,
        "target": target,
        "is_pad": pad,
        "episode_of_chunk": ep_of_pick,
    }


def _horizon(horizon: int | None, chunk: int) -> int:
    if horizon is not None and not 1 <= int(horizon) <= chunk:
        raise ValueError(
            f"horizon={horizon}: expected 1..{chunk} (the steps of the policy's {chunk}-step chunk "
            "to evaluate; null: all of them)"
        )
    return int(horizon or chunk)


def _check_same_mode(root: Path, space: ActionSpace) -> None:
    from dexroam_train.core.dataset_meta import DexroamDatasetMetadata

    recorded = DexroamDatasetMetadata(root).action_space
    if recorded != space:
        raise ValueError(
            f"{root / 'meta/dexroam.json'}: the dataset's actions are {recorded.mode}, the "
            f"policy's {space.mode}: its recorded chunks cannot be compared with the predictions"
        )


def _chunk_dataset(root: Path, episodes: Sequence[int], horizon: int):
    """The episodes as a LeRobotDataset whose items carry the next `horizon` recorded actions."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    name = "local/" + root.name
    fps = LeRobotDataset(name, root=root, episodes=list(episodes), video_backend="pyav").fps
    return LeRobotDataset(
        name,
        root=root,
        episodes=list(episodes),
        video_backend="pyav",
        delta_timestamps={layout.ACTION_KEY: [k / fps for k in range(horizon)]},
    )


def _predict_chunks(
    deployed,
    ds,
    picks: np.ndarray,
    source_of: dict[int, str],
    horizon: int,
    batch_size: int,
    seed: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(pred, target, is_pad, episode of each chunk) for the picked frames, in batches."""
    import torch
    from tqdm.auto import tqdm

    preds, targets, pads, pick_eps = [], [], [], []
    torch.manual_seed(seed)
    for start in tqdm(range(0, len(picks), batch_size), desc="offline eval", unit="batch"):
        items = [ds[int(i)] for i in picks[start : start + batch_size]]
        batch = torch.utils.data.default_collate(items)
        batch[layout.SOURCE_ID_KEY] = torch.tensor(
            [layout.source_id(source_of[int(e)]) for e in batch["episode_index"]],
            dtype=torch.long,
        )
        target = batch.pop(layout.ACTION_KEY)
        is_pad = batch.pop(f"{layout.ACTION_KEY}_is_pad", None)
        chunk = deployed.predict_batch(batch)[:, :horizon]
        preds.append(chunk)
        targets.append(target.numpy()[:, : chunk.shape[1]])
        pads.append(
            np.zeros(chunk.shape[:2], bool)
            if is_pad is None
            else is_pad.numpy()[:, : chunk.shape[1]]
        )
        pick_eps.append(batch["episode_index"].numpy().reshape(-1))
    return (
        np.concatenate(preds),
        np.concatenate(targets),
        np.concatenate(pads),
        np.concatenate(pick_eps),
    )


def _plot_episodes(
    ds, pred: np.ndarray, ep_of_pick: np.ndarray, starts: np.ndarray, plot_dir: Path, most: int
) -> list[str]:
    """PNGs of the first `most` episodes' predicted chunks against their recorded actions."""
    ep_col = np.asarray(ds.hf_dataset["episode_index"]).reshape(-1)
    plots = []
    for e in list(dict.fromkeys(ep_of_pick.tolist()))[:most]:
        sel = ep_of_pick == e
        recorded = np.asarray(
            np.stack(ds.hf_dataset[np.flatnonzero(ep_col == e)][layout.ACTION_KEY])
        )
        path = plot_dir / f"offline_episode_{e}.png"
        title = f"{Path(ds.root).name} episode {e}: predicted chunks vs recorded actions"
        plots.append(
            str(plot_trajectories(pred[sel], recorded, path, title=title, starts=starts[sel]))
        )
    return plots
