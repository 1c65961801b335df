"""``eqa train ...``: the training stages, each with presets, resumable, TensorBoard curves."""

from __future__ import annotations

from pathlib import Path

import typer

from eqa.cli.common import console, emit_json, fail, progress_bar

app = typer.Typer(
    help="Train the paper's models (presets: tiny, cpu, paper).", no_args_is_help=True
)


@app.command()
def cnn(
    data: Path = typer.Option(..., "--data", help="Dataset folder (from `eqa dataset build`)."),
    run: Path = typer.Option(
        Path("runs/cpu"), "--run", help="Run folder for checkpoints and logs."
    ),
    preset: str = typer.Option("cpu", "--preset", help="tiny, cpu or paper."),
    seed: int = typer.Option(0, "--seed"),
    epochs: int | None = typer.Option(None, "--epochs", help="Override the preset."),
    as_json: bool = typer.Option(False, "--json", help="Print the metrics as JSON on stdout."),
) -> None:
    """Multitask pretraining (segmentation, depth, RGB); writes RUN/cnn.pt and a picture."""
    from eqa.data.format import DatasetFormatError
    from eqa.train.cnn import CNNConfig, train_cnn
    from eqa.train.common import make_config

    try:
        cfg = make_config(CNNConfig, preset, "cnn", seed=seed, epochs=epochs)
        m = train_cnn(cfg, data, run, progress=progress_bar)
    except (ValueError, DatasetFormatError) as e:
        raise fail(str(e)) from None
    if as_json:
        emit_json(m)
    console.print(
        f"val: segmentation mIoU {m['seg_miou']:.3f}, depth error {m['depth_abs_error_m']:.3f} m, "
        f"RGB error {m['rgb_abs_error']:.3f}; {run}/cnn.pt, {run}/cnn_predictions.png"
    )


@app.command()
def vqa(
    data: Path = typer.Option(..., "--data", help="Dataset folder (from `eqa dataset build`)."),
    run: Path = typer.Option(Path("runs/cpu"), "--run", help="Run folder (holding cnn.pt)."),
    preset: str = typer.Option("cpu", "--preset", help="tiny, cpu or paper."),
    model: str = typer.Option("vqa", "--model", help="vqa (question + frames) or blind."),
    seed: int = typer.Option(0, "--seed"),
    cnn_ckpt: Path | None = typer.Option(
        None, "--cnn", help="Pretrained CNN (default RUN/cnn.pt)."
    ),
    epochs: int | None = typer.Option(None, "--epochs", help="Override the preset."),
    as_json: bool = typer.Option(False, "--json", help="Print the metrics as JSON on stdout."),
) -> None:
    """Train the VQA model on the last 5 expert frames (or the blind model); RUN/{vqa,blind}.pt."""
    from eqa.data.format import DatasetFormatError
    from eqa.train.common import make_config
    from eqa.train.vqa import VQAConfig, train_vqa

    try:
        cfg = make_config(VQAConfig, preset, "vqa", seed=seed, model=model, epochs=epochs)
        m = train_vqa(cfg, data, cnn_ckpt or run / "cnn.pt", run, progress=progress_bar)
    except (ValueError, FileNotFoundError, DatasetFormatError) as e:
        raise fail(str(e)) from None
    if as_json:
        emit_json(m)
    console.print(f"{model}: val accuracy {100 * m['val_accuracy']:.1f}%; {run}/{model}.pt")


@app.command()
def nav(
    data: Path = typer.Option(..., "--data", help="Dataset folder (from `eqa dataset build`)."),
    run: Path = typer.Option(Path("runs/cpu"), "--run", help="Run folder (holding cnn.pt)."),
    model: str = typer.Option(
        "pacman", "--model", help="reactive, lstm, reactive-q, lstm-q or pacman."
    ),
    preset: str = typer.Option("cpu", "--preset", help="tiny, cpu or paper."),
    seed: int = typer.Option(0, "--seed"),
    epochs: int | None = typer.Option(None, "--epochs", help="Override the preset."),
    as_json: bool = typer.Option(False, "--json", help="Print the metrics as JSON on stdout."),
) -> None:
    """Imitation learning of a navigator on the expert paths; writes RUN/nav_MODEL.pt."""
    from eqa.data.format import DatasetFormatError
    from eqa.train.common import make_config
    from eqa.train.nav import NavConfig, train_nav

    try:
        cfg = make_config(NavConfig, preset, "nav", seed=seed, model=model, epochs=epochs)
        m = train_nav(cfg, data, run, progress=progress_bar)
    except (ValueError, FileNotFoundError, DatasetFormatError) as e:
        raise fail(str(e)) from None
    if as_json:
        emit_json(m)
    console.print(
        f"{model}: val loss {m['val_loss']:.3f}, action accuracy {100 * m['val_accuracy']:.1f}%; "
        f"{run}/nav_{model}.pt"
    )


@app.command()
def rl(
    data: Path = typer.Option(..., "--data", help="Dataset folder (from `eqa dataset build`)."),
    run: Path = typer.Option(
        Path("runs/cpu"), "--run", help="Run folder (cnn.pt, vqa.pt, nav_pacman.pt)."
    ),
    preset: str = typer.Option("cpu", "--preset", help="tiny, cpu or paper."),
    seed: int = typer.Option(0, "--seed"),
    iterations: int | None = typer.Option(None, "--iterations", help="Override the preset."),
    workers: int | None = typer.Option(None, "--workers", help="Rollout processes (one per core)."),
    as_json: bool = typer.Option(False, "--json", help="Print the metrics as JSON on stdout."),
) -> None:
    """REINFORCE fine-tuning of PACMAN with live rollouts; writes RUN/nav_pacman-rl.pt."""
    from eqa.data.format import DatasetFormatError
    from eqa.train.common import make_config
    from eqa.train.rl import RLConfig, train_rl

    try:
        cfg = make_config(RLConfig, preset, "rl", seed=seed, iterations=iterations)
        m = train_rl(cfg, data, run, workers=workers, progress=progress_bar)
    except (ValueError, FileNotFoundError, DatasetFormatError) as e:
        raise fail(str(e)) from None
    if as_json:
        emit_json(m)
    console.print(
        f"PACMAN-RL+Q: {m['iterations']} iterations, curriculum at T-{m['curriculum_level']}, "
        f"moving-average reward {m['moving_average_reward']:.3f}; {run}/nav_pacman-rl.pt"
    )
