"""``eqa train ...``: the training stages, each with presets, resumable, TensorBoard curves."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import typer

from eqa.cli.common import (
    ANSWER_MODELS,
    NAV_MODELS,
    PPO_ANSWERERS,
    choice,
    console,
    emit_json,
    fail,
    log,
    out_folder,
    progress_bar,
    ray_option,
    train_presets,
    user_errors,
)

app = typer.Typer(
    help="Train the paper's models (presets: tiny, cpu, paper).", no_args_is_help=True
)


def _train(
    config: Callable[[], Any],
    train: Callable[[Any], dict],
    as_json: bool,
    summary: Callable[[dict], str],
) -> None:
    """Build the stage's config, train, print the metrics; errors become one clear line."""
    try:
        m = train(config())
    except user_errors() as e:
        raise fail(str(e)) from None
    if as_json:
        emit_json(m)
        log.print(summary(m))
    else:
        console.print(summary(m))


@app.command()
def cnn(
    data: Path = typer.Option(..., "--data", help="Dataset folder (from `eqa dataset build`)."),
    run: Path = typer.Option(
        Path("runs/cpu"), "--run", callback=out_folder, help="Run folder for checkpoints and logs."
    ),
    preset: str = choice("cpu", "--preset", train_presets, "tiny, cpu or paper."),
    seed: int = typer.Option(0, "--seed", min=0),
    epochs: int | None = typer.Option(None, "--epochs", min=1, help="Override the preset."),
    as_json: bool = typer.Option(False, "--json", help="Print the metrics as JSON on stdout."),
) -> None:
    """Multitask pretraining (segmentation, depth, RGB); writes RUN/cnn.pt and a picture."""
    _train_frames("cnn", data, run, preset, seed, epochs, as_json)


@app.command()
def perception(
    data: Path = typer.Option(..., "--data", help="Dataset folder (from `eqa dataset build`)."),
    run: Path = typer.Option(
        Path("runs/cpu"), "--run", callback=out_folder, help="Run folder for checkpoints and logs."
    ),
    preset: str = choice("cpu", "--preset", train_presets, "tiny, cpu or paper."),
    seed: int = typer.Option(0, "--seed", min=0),
    epochs: int | None = typer.Option(None, "--epochs", min=1, help="Override the preset."),
    object_views: float | None = typer.Option(
        None,
        "--object-views",
        min=0.0,
        max=1.0,
        help="Share of the train frames that look at an object up close (override the preset).",
    ),
    near_views: float | None = typer.Option(
        None,
        "--near-views",
        min=0.0,
        max=1.0,
        help="Share of the train frames that keep a random heading, walls up close included"
        " (override the preset).",
    ),
    init: Path | None = typer.Option(
        None,
        "--init",
        exists=True,
        dir_okay=False,
        help="Fine-tune this perception.pt instead of training from scratch.",
    ),
    context: bool | None = typer.Option(
        None,
        "--context/--no-context",
        help="Give the deepest stage the whole frame's features and each row's height"
        " (override the preset).",
    ),
    depth_loss: str | None = typer.Option(
        None,
        "--depth-loss",
        help="smooth_l1 (on metres) or log_l1 (on log depth); override the preset.",
    ),
    lr: float | None = typer.Option(None, "--lr", min=0.0, help="Override the preset."),
    stages: str | None = typer.Option(
        None,
        "--stages",
        help="The encoder's four channel counts, e.g. 32,64,128,192 (default 16,32,64,96).",
    ),
    decoder_width: int | None = typer.Option(
        None, "--decoder-width", min=1, help="The decoder's channels (default 32)."
    ),
    bf16: bool | None = typer.Option(
        None,
        "--bf16/--no-bf16",
        help="Compute in bfloat16 (CPU autocast; 1.4-1.9x faster with AVX-512 BF16);"
        " override the preset.",
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the metrics as JSON on stdout."),
) -> None:
    """The modular navigator's perception (segmentation and depth from RGB); RUN/perception.pt."""
    _train_frames(
        "perception", data, run, preset, seed, epochs, as_json,
        object_views=object_views, near_views=near_views, init=str(init) if init else None,
        lr=lr, context=context, depth_loss=depth_loss, stages=_channels(stages),
        decoder_width=decoder_width, bf16=bf16,
    )  # fmt: skip


def _channels(text: str | None) -> tuple[int, ...] | None:
    """``--stages 32,64,128,192`` as a tuple; a clear error for anything else."""
    if text is None:
        return None
    try:
        out = tuple(int(v) for v in text.split(","))
    except ValueError:
        out = ()
    if len(out) != 4 or min(out) < 1:
        raise typer.BadParameter(
            f"--stages takes four positive channel counts like 32,64,128,192, got {text!r}"
        )
    return out


def _train_frames(kind: str, data, run, preset, seed, epochs, as_json, **overrides: Any) -> None:
    """`train cnn` and `train perception`: one trainer, the same frames and metrics."""
    from eqa.train.cnn import CNNConfig, train_cnn
    from eqa.train.common import make_config

    _train(
        lambda: make_config(
            CNNConfig,
            preset,
            kind,
            seed=seed,
            epochs=epochs,
            **overrides,
        ),
        lambda cfg: train_cnn(cfg, data, run, progress=progress_bar, kind=kind),
        as_json,
        lambda m: (
            f"val: segmentation mIoU {m['seg_miou']:.3f}, depth error "
            f"{m['depth_abs_error_m']:.3f} m, RGB error {m['rgb_abs_error']:.3f}; "
            f"{run}/{kind}.pt, {run}/{kind}_predictions.png"
        ),
    )


@app.command()
def vqa(
    data: Path = typer.Option(..., "--data", help="Dataset folder (from `eqa dataset build`)."),
    run: Path = typer.Option(
        Path("runs/cpu"), "--run", callback=out_folder, help="Run folder (holding cnn.pt)."
    ),
    preset: str = choice("cpu", "--preset", train_presets, "tiny, cpu or paper."),
    model: str = choice("vqa", "--model", ANSWER_MODELS, "vqa (question + frames) or blind."),
    seed: int = typer.Option(0, "--seed", min=0),
    cnn_ckpt: Path | None = typer.Option(
        None, "--cnn", help="Pretrained CNN (default RUN/cnn.pt)."
    ),
    epochs: int | None = typer.Option(None, "--epochs", min=1, help="Override the preset."),
    as_json: bool = typer.Option(False, "--json", help="Print the metrics as JSON on stdout."),
) -> None:
    """Train the VQA model on the last 5 expert frames (or the blind model); RUN/{vqa,blind}.pt."""
    from eqa.train.common import make_config
    from eqa.train.vqa import VQAConfig, train_vqa

    _train(
        lambda: make_config(VQAConfig, preset, "vqa", seed=seed, model=model, epochs=epochs),
        lambda cfg: train_vqa(cfg, data, cnn_ckpt or run / "cnn.pt", run, progress=progress_bar),
        as_json,
        lambda m: (
            f"{model}: "
            + ", ".join(
                f"{k.replace('_', ' ')} {v:.3f}" for k, v in m.items() if k.startswith("val_")
            )
            + f"; {run}/{model}.pt"
        ),
    )


@app.command()
def nav(
    data: Path = typer.Option(..., "--data", help="Dataset folder (from `eqa dataset build`)."),
    run: Path = typer.Option(
        Path("runs/cpu"), "--run", callback=out_folder, help="Run folder (holding cnn.pt)."
    ),
    model: str = choice(
        "pacman", "--model", NAV_MODELS, "reactive, lstm, reactive-q, lstm-q or pacman."
    ),
    preset: str = choice("cpu", "--preset", train_presets, "tiny, cpu or paper."),
    seed: int = typer.Option(0, "--seed", min=0),
    epochs: int | None = typer.Option(None, "--epochs", min=1, help="Override the preset."),
    as_json: bool = typer.Option(False, "--json", help="Print the metrics as JSON on stdout."),
    ray: str | None = ray_option(),
) -> None:
    """Imitation learning of a navigator on the expert paths; writes RUN/nav_MODEL.pt."""
    from eqa.train.common import make_config
    from eqa.train.nav import NavConfig, train_nav

    _train(
        lambda: make_config(NavConfig, preset, "nav", seed=seed, model=model, epochs=epochs),
        lambda cfg: train_nav(cfg, data, run, progress=progress_bar),
        as_json,
        lambda m: (
            f"{model}: val loss {m['val_loss']:.3f}, action accuracy "
            f"{100 * m['val_accuracy']:.1f}%; {run}/nav_{model}.pt"
        ),
    )


@app.command()
def rl(
    data: Path = typer.Option(..., "--data", help="Dataset folder (from `eqa dataset build`)."),
    run: Path = typer.Option(
        Path("runs/cpu"),
        "--run",
        callback=out_folder,
        help="Run folder (cnn.pt, vqa.pt, nav_pacman.pt).",
    ),
    preset: str = choice("cpu", "--preset", train_presets, "tiny, cpu or paper."),
    seed: int = typer.Option(0, "--seed", min=0),
    iterations: int | None = typer.Option(None, "--iterations", min=1, help="Override the preset."),
    workers: int | None = typer.Option(
        None, "--workers", min=1, help="Rollout processes (one per core)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the metrics as JSON on stdout."),
    ray: str | None = ray_option(),
) -> None:
    """REINFORCE fine-tuning of PACMAN with live rollouts; writes RUN/nav_pacman-rl.pt."""
    from eqa.train.common import make_config
    from eqa.train.rl import RLConfig, train_rl

    _train(
        lambda: make_config(RLConfig, preset, "rl", seed=seed, iterations=iterations),
        lambda cfg: train_rl(cfg, data, run, workers=workers, progress=progress_bar),
        as_json,
        lambda m: (
            f"PACMAN-RL+Q: {m['iterations']} iterations, curriculum at "
            f"T-{m['curriculum_level']}, moving-average reward {m['moving_average_reward']:.3f}; "
            f"{run}/nav_pacman-rl.pt"
        ),
    )


@app.command()
def ppo(
    data: Path = typer.Option(..., "--data", help="Dataset folder (from `eqa dataset build`)."),
    run: Path = typer.Option(
        Path("runs/cpu"),
        "--run",
        callback=out_folder,
        help="Run folder (cnn.pt, vqa.pt, nav_lstm-q-dagger.pt or nav_lstm-q.pt).",
    ),
    preset: str = choice("cpu", "--preset", train_presets, "tiny, cpu or paper."),
    seed: int = typer.Option(0, "--seed", min=0),
    iterations: int | None = typer.Option(None, "--iterations", min=1, help="Override the preset."),
    workers: int | None = typer.Option(
        None, "--workers", min=1, help="Rollout processes (one per core)."
    ),
    view_reward: float | None = typer.Option(
        None,
        "--view-reward",
        min=0.0,
        help="Also reward stopping with the question's object in view (default 0: the paper's).",
    ),
    answerer: str = choice(
        "vqa",
        "--answerer",
        PPO_ANSWERERS,
        "Whose right answers pay: vqa or vqa-nav (RUN/vqa-nav.pt).",
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the metrics as JSON on stdout."),
    ray: str | None = ray_option(),
) -> None:
    """Recurrent PPO (GAE, clipped ratio) of LSTM+Q from its best imitation weights."""
    from eqa.train.common import make_config
    from eqa.train.ppo import PPOConfig, train_ppo

    _train(
        lambda: make_config(
            PPOConfig,
            preset,
            "ppo",
            seed=seed,
            iterations=iterations,
            view_reward=view_reward,
            answerer=answerer,
        ),
        lambda cfg: train_ppo(cfg, data, run, workers=workers, progress=progress_bar),
        as_json,
        lambda m: (
            f"LSTM+Q-PPO: {m['iterations']} iterations from nav_{m['start']}.pt, "
            f"{m['rollout_steps']} steps at {m['steps_per_second']:.0f} steps/s (rollouts and "
            f"updates); {run}/nav_lstm-q-ppo.pt"
        ),
    )


@app.command()
def dagger(
    data: Path = typer.Option(..., "--data", help="Dataset folder (from `eqa dataset build`)."),
    run: Path = typer.Option(
        Path("runs/cpu"),
        "--run",
        callback=out_folder,
        help="Run folder (cnn.pt, vqa.pt, nav_lstm-q.pt).",
    ),
    preset: str = choice("cpu", "--preset", train_presets, "tiny, cpu or paper."),
    seed: int = typer.Option(0, "--seed", min=0),
    rounds: int | None = typer.Option(None, "--rounds", min=1, help="Override the preset."),
    workers: int | None = typer.Option(
        None, "--workers", min=1, help="Rollout processes (one per core)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the metrics as JSON on stdout."),
    ray: str | None = ray_option(),
) -> None:
    """DAgger on LSTM+Q with the exact expert's labels; writes RUN/nav_lstm-q-dagger.pt."""
    from eqa.train.common import make_config
    from eqa.train.dagger import DaggerConfig, train_dagger

    _train(
        lambda: make_config(DaggerConfig, preset, "dagger", seed=seed, rounds=rounds),
        lambda cfg: train_dagger(cfg, data, run, workers=workers, progress=progress_bar),
        as_json,
        lambda m: (
            f"LSTM+Q-DAgger: {m['rounds']} rounds, {m['aggregated_episodes']} episodes "
            f"aggregated, last round stop {100 * m['history'][-1]['stop']:.0f}%, d_T "
            f"{m['history'][-1]['d_T']:.2f} m; {run}/nav_lstm-q-dagger.pt"
        ),
    )


@app.command("vqa-nav")
def vqa_nav(
    data: Path = typer.Option(..., "--data", help="Dataset folder (from `eqa dataset build`)."),
    run: Path = typer.Option(
        Path("runs/cpu"),
        "--run",
        callback=out_folder,
        help="Run folder (cnn.pt, vqa.pt and the navigators whose frames it learns from).",
    ),
    preset: str = choice("cpu", "--preset", train_presets, "tiny, cpu or paper."),
    seed: int = typer.Option(0, "--seed", min=0),
    epochs: int | None = typer.Option(None, "--epochs", min=1, help="Override the preset."),
    navigators: str | None = typer.Option(
        None,
        "--navigators",
        help="Whose frames, comma-separated (nav_NAME.pt in the run, NAME+Look for it looking "
        "before it answers, Forward-only, Random, Modular-CNN, Modular-True); default: the "
        "preset's.",
    ),
    workers: int | None = typer.Option(
        None, "--workers", min=1, help="Rollout processes (one per core)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the metrics as JSON on stdout."),
    ray: str | None = ray_option(),
) -> None:
    """Fine-tune the VQA on navigators' own last frames; writes RUN/vqa-nav.pt."""
    from eqa.train.common import make_config
    from eqa.train.vqa_nav import VQANavConfig, train_vqa_nav

    whose = tuple(n.strip() for n in navigators.split(",")) if navigators else None
    _train(
        lambda: make_config(
            VQANavConfig, preset, "vqa-nav", seed=seed, epochs=epochs, navigators=whose
        ),
        lambda cfg: train_vqa_nav(cfg, data, run, workers=workers, progress=progress_bar),
        as_json,
        lambda m: (
            f"vqa-nav: accuracy on val navigators' frames {100 * m['val_accuracy_before']:.1f}% "
            f"-> {100 * m['val_accuracy']:.1f}%; {run}/vqa-nav.pt"
        ),
    )
