"""``objm serve``: an HTTP JSON matching service holding one loaded matcher (:mod:`objm.deploy.service`)."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

HELP = (
    "Serve matching over HTTP: one matcher loaded once, POST /match, GET /health, GET /config.\n\n"
    "The overrides are objm run's (matcher, prompts, assigner, device …). A request sends both images "
    "and their masks as base64 PNGs (objm.deploy.client.match does it with the standard library "
    "only); with --allow-paths DIR it may name files inside DIR instead. Bodies over --max-body-mb "
    "get 413; bad input gets 400 with a one-line JSON error.\n\n"
    "Example: objm serve matcher=colour_hist --port 8765"
)


def register(app: typer.Typer) -> None:
    """Add the ``serve`` command to ``app``."""
    from objm.deploy import DEFAULT_HOST, DEFAULT_MAX_BODY_BYTES, DEFAULT_PORT  # light: no fastapi, no numpy

    @app.command("serve", help=HELP, context_settings={"allow_extra_args": True, "ignore_unknown_options": True,
                                                       "help_option_names": ["-h", "--help"]})
    def serve(
        overrides: Optional[List[str]] = typer.Argument(None, help="Hydra overrides as for objm run, e.g. "
                                                        "matcher=clip_semfeat prompts=file prompts.path=tuned.yaml.",
                                                        show_default=False),
        host: str = typer.Option(DEFAULT_HOST, "--host", help="Address to listen on (0.0.0.0: every interface; "
                                 "the service has no authentication)."),
        port: int = typer.Option(DEFAULT_PORT, "--port", help="Port to listen on."),
        labels: Optional[str] = typer.Option(None, "--labels", help="Default class names for requests that send "
                                             "none: mug,bowl or a file (as objm match --labels)."),
        allow_paths: Optional[Path] = typer.Option(None, "--allow-paths", help="Let requests name image and mask "
                                                   "files inside this folder (image_path, masks_path)."),
        max_body_mb: float = typer.Option(DEFAULT_MAX_BODY_BYTES / 2**20, "--max-body-mb",
                                          help="Largest request body in MiB (larger: 413)."),
        log_level: str = typer.Option("warning", "--log-level", help="uvicorn's log level (info logs each "
                                      "request)."),
    ) -> None:
        from objm.cli.match_cmd import parse_labels
        from objm.console import err
        from objm.deploy.api import Matcher
        from objm.deploy.service import create_app, serve as run_service
        from objm.errors import ConfigError

        if not 0 < port < 65536:
            raise ConfigError(f"--port {port} must be in 1…65535")
        if not max_body_mb > 0:
            raise ConfigError(f"--max-body-mb {max_body_mb} must be positive")
        from objm.runs.runlog import console_logging

        with console_logging():  # the model's warnings (random weights…) as `objm run` prints them
            matcher = Matcher.from_config(list(overrides or []), labels=parse_labels(labels))
        application = create_app(matcher, max_body_bytes=int(max_body_mb * 2**20), paths_root=allow_paths)
        err.print(f"objm serve: http://{host}:{port} — matcher {matcher.names['matcher']}, POST /match, GET /health, "
                  f"GET /config" + (f"; files under {allow_paths.resolve()}" if allow_paths else "")
                  + " (Ctrl-C stops)", highlight=False, soft_wrap=True)
        run_service(application, host=host, port=port, log_level=log_level, access_log=log_level in ("info", "debug",
                                                                                                     "trace"))
