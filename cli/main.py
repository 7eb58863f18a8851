"""``hgait``: the command-line entry point. Each command lives in its own module and imports
Warp, MuJoCo and torch only when it runs, so ``hgait validate`` stays fast and GPU-free."""

from __future__ import annotations

import os
import signal
import threading
from typing import Annotated


def _exit_as_ctrl_c(signum, frame) -> None:
    os._exit(130)  # nothing is written before the commands are loaded: nothing to clean up


# Ctrl-C while Python loads the commands: exit as Ctrl-C does, without a traceback. A handler, not only an
# except: an extension (pydantic-core, building a model's validator) may turn the KeyboardInterrupt into an
# error of its own. Python's own handler comes back once the commands are loaded (train has its own).
_sigint = signal.getsignal(signal.SIGINT)
_guarded = threading.current_thread() is threading.main_thread() and _sigint is signal.default_int_handler
if _guarded:
    signal.signal(signal.SIGINT, _exit_as_ctrl_c)
try:
    import typer

    from cli import bench, eval, experiment, export, play, render, report, sweep, train, validate
except KeyboardInterrupt:  # where the handler could not be installed
    raise SystemExit(130) from None
finally:
    if _guarded:
        signal.signal(signal.SIGINT, _sigint)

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
