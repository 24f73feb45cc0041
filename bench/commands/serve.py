"""``bench serve``: the REST API and the control room's page."""

from __future__ import annotations

import typer

from bench.commands.console import console
from bench.commands.options import PILOT_DISPLAY, SIM_LEVER

__all__ = ["serve"]


def serve(
    sim: str = typer.Option(None, "--sim", help="embedded simulated rig: fast or realtime "
                            "[default: the service file's, else fast]"),
    sim_transport: str = typer.Option(None, "--sim-transport", help="the embedded rig in a "
                                      "process of its own or a thread: process or thread "
                                      "[default: the service file's, else thread]"),
    config: str = typer.Option(None, "--config", help="rig configuration TOML (external rig)"),
    service_config: str = typer.Option(None, "--service-config", help="service TOML; its "
                                       "values stand unless an option here is given"),
    host: str = typer.Option(None, "--host", help="[default: 127.0.0.1]"),
    port: int = typer.Option(None, "--port", min=0, max=65535, help="[default: 8000]"),
    data: str = typer.Option(None, "--data", help="data directory (recordings, catalog) "
                             "[default: data]"),
    tokens: str = typer.Option(None, "--tokens", help="tokens file [default: tokens.json]"),
    database_url: str = typer.Option(None, "--database-url", help="SQLAlchemy URL"),
    sim_lever: str = SIM_LEVER,
    study: list[str] = typer.Option(None, "--study", help="a study file runs may be filed "
                                    "under (repeat for several)"),
    pilot_display: str = PILOT_DISPLAY,
) -> None:
    """Serve the REST API (uvicorn) on loopback unless told otherwise."""
    import uvicorn

    from bench.service.api import create_app
    from bench.service.config import ServiceConfig, load_service_config, with_overrides

    try:
        base = load_service_config(service_config) if service_config else ServiceConfig()
        cfg = with_overrides(base, host=host, port=port, data_dir=data, tokens_file=tokens,
                             database_url=database_url, sim=sim, sim_transport=sim_transport,
                             rig_config=config, sim_lever=sim_lever,
                             studies=tuple(study) if study else None,
                             pilot_display=pilot_display)
        if cfg.sim_lever is not None:
            from drivers.config import load_lever

            load_lever(cfg.sim_lever)  # a bad file is said now, not when the service starts
        from bench.study.design import load_studies

        load_studies(cfg.studies)
    except ValueError as exc:
        console.print(f"[red]bad service configuration:[/red] {exc}")
        raise typer.Exit(2) from exc
    from bench.catalog import CatalogError

    try:
        service = create_app(cfg)
    except CatalogError as exc:
        console.print(f"[red]cannot open the catalog:[/red] {exc}")
        raise typer.Exit(2) from exc
    uvicorn.run(service, host=cfg.host, port=cfg.port, log_level="warning")
