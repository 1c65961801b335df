"""``eqa web``: the tele-operation and viewer pages on uvicorn."""

from __future__ import annotations

import os
from pathlib import Path

import typer


def default_data() -> Path:
    """The embedded default: the demo's tiny dataset on unseen houses, built on first start."""
    from eqa.cli.common import log, progress_bar
    from eqa.data.build import build_dataset
    from eqa.data.config import load_config

    home = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "eqa" / "web-tiny-s1"
    if not (home / "dataset.json").exists():
        log.print(f"building the embedded default dataset in {home} (once)")
        build_dataset(load_config("tiny", seed=1), home, workers=2, progress=progress_bar)
    return home


def web(
    data: Path | None = typer.Option(
        None, "--data", help="Dataset folder; default: a tiny dataset built on first start."
    ),
    ckpt: Path | None = typer.Option(
        None, "--ckpt", help="Checkpoint folder for the viewer (default: the shipped ones)."
    ),
    host: str = typer.Option(
        "127.0.0.1", "--host", help="Interface to bind (loopback by default)."
    ),
    port: int = typer.Option(8000, "--port", min=0, max=65535, help="TCP port (0: any free one)."),
    test_mode: bool = typer.Option(
        False, "--test-mode", hidden=True, help="Flag recorded episodes as tests (never counted)."
    ),
) -> None:
    """Drive the agent in a browser (records DATA/demos.sqlite) and watch agents' episodes."""
    import socket

    import uvicorn

    from eqa.cli.common import fail, log, user_errors
    from eqa.web.app import create_app
    from eqa.web.service import DriveService

    try:
        drive = DriveService(data if data is not None else default_data(), ckpt, test_mode)
    except user_errors() as e:
        raise fail(str(e)) from None
    sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as e:
        raise fail(f"cannot listen on {host}:{port} ({e.strerror}); pick another --port") from None
    bound = sock.getsockname()[1]
    shown = f"[{host}]" if ":" in host else host
    print(f"eqa web: http://{shown}:{bound}/ (Drive), http://{shown}:{bound}/watch (Watch); "
          f"recording to {drive.db_path}", flush=True)  # fmt: skip
    log.print("Ctrl-C stops the server")
    config = uvicorn.Config(create_app(drive), log_level="warning", access_log=False)
    server = uvicorn.Server(config)
    try:
        server.run(sockets=[sock])
    finally:
        drive.close()
