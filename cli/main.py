"""``hgait``: the command-line entry point. Each command lives in its own module and imports
Warp, MuJoCo and torch only when it runs, so ``hgait validate`` stays fast and GPU-free."""

from __future__ import annotations

import os
from typing import Annotated

try:
    import typer

    from cli import bench, eval, experiment, export, play, render, report, sweep, train, validate
except KeyboardInterrupt:  # Ctrl-C while Python loads the commands: exit as Ctrl-C does, without a traceback
    raise SystemExit(130) from None

app = typer.Typer(
    name="hgait",
    help="Learn multiple quadruped gaits with hierarchical RL on MuJoCo Warp.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def options(
    verbose: Annotated[
        bool,
        typer.Option("--verbose", help="Warp's own messages (greeting, module loads) on stderr; also HGAIT_VERBOSE=1"),
    ] = False,
) -> None:
    """Learn multiple quadruped gaits with hierarchical RL on MuJoCo Warp."""
    from hgait_warp.sim.warp_log import configure

    configure(verbose or os.environ.get("HGAIT_VERBOSE", "") not in ("", "0"))


app.command("validate")(validate.validate)
app.command("schema")(validate.schema)
app.command("train")(train.train)
app.command("bench")(bench.bench)
app.command("eval")(eval.evaluate)
app.command("report")(report.report)
app.command("experiment")(experiment.experiment)
app.command("sweep")(sweep.sweep)
app.command("render")(render.render)
app.command("play")(play.play)
app.command("export")(export.export)


def main() -> None:
    try:
        app()
    except KeyboardInterrupt:  # Ctrl-C while typer builds the commands, before any command's own handler
        raise SystemExit(130) from None


if __name__ == "__main__":
    main()
