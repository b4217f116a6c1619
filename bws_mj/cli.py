"""bws: check the control design of a dynamic body-weight-support device.

Each subcommand lives in its own module under bws_mj/commands/ with
``add_parser(subparsers)`` and ``run(args) -> int``; none does work at import time.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import NoReturn

from bws_mj import __version__
from bws_mj.errors import BwsError

#: Subcommand name -> module (imported only when the subcommand runs).
COMMANDS = {
    "simulate": "bws_mj.commands.simulate",
    "reproduce": "bws_mj.commands.reproduce",
    "validate": "bws_mj.commands.validate",
    "render": "bws_mj.commands.render",
    "stability": "bws_mj.commands.stability",
    "inspect": "bws_mj.commands.inspect",
    "export": "bws_mj.commands.export",
    "params": "bws_mj.commands.params",
    "safety": "bws_mj.commands.safety",
    "viewer": "bws_mj.commands.viewer",
    "sweep": "bws_mj.commands.sweep",
    "study": "bws_mj.commands.study",
    "layout": "bws_mj.commands.layout",
    "design": "bws_mj.commands.design",
    "identify": "bws_mj.commands.identify",
}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # argparse exits 2 with usage: keep that contract
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """Returns the parser of every available subcommand."""
    parser = _Parser(prog="bws", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"bws-mj {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for modname in COMMANDS.values():
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name == modname:
                continue  # command not built yet
            raise
        mod.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Runs the ``bws`` command line; returns the exit code (0 ok, 2 bad input, 3 diverged,
    4 disk full, 130 / 143 / 129 stopped by SIGINT / SIGTERM / SIGHUP). Signal handling: bws_mj.interrupts;
    the handlers it installs are put back before it returns (see :func:`console`)."""
    # Here, not at the top: `from bws_mj import cli` loads only what the parser needs.
    from bws_mj import interrupts

    old = interrupts.install()
    try:
        return _command(argv)
    finally:
        interrupts.uninstall(old)
        # Here, not at the top: it loads numpy, which `from bws_mj import cli` does not.
        from bws_mj.mcap.provenance import set_deterministic

        set_deterministic(False)  # --deterministic holds for one command


def console() -> None:
    """The ``bws`` console script: :func:`main`, whose signal handling stays until the
    interpreter exits (a late signal is ignored, not raised into the exit)."""
    # Here, not at the top: `from bws_mj import cli` loads only what the parser needs.
    from bws_mj import interrupts

    interrupts.install()
    _no_gl_in_this_process(sys.argv[1:])
    sys.exit(_command(None))


#: Whether :func:`_no_gl_in_this_process` set MUJOCO_GL (the user did not).
_GL_DISABLED_BY_BWS = False


def _no_gl_in_this_process(args: list[str]) -> None:
    """Sets ``MUJOCO_GL=disable`` for the ``bws`` process where the user left it unset and the
    command is not ``viewer``, the only one that draws in this process (``bws render`` draws in
    a worker process that sets its own MUJOCO_GL).

    Unset, MuJoCo and dm_control take GLFW at import, and the glfw package reads its library's
    version by running a Python child on pipes: about 20 ms of every command, and a child that
    printed a traceback (BrokenPipeError) onto bws's stderr when a signal ended bws's start-up
    beside it."""
    global _GL_DISABLED_BY_BWS
    command = next((a for a in args if not a.startswith("-")), None)
    if "MUJOCO_GL" not in os.environ and command != "viewer":
        os.environ["MUJOCO_GL"] = "disable"
        _GL_DISABLED_BY_BWS = True


def _command(argv: list[str] | None) -> int:
    # Here, not at the top: `from bws_mj import cli` loads only what the parser needs.
    from bws_mj import interrupts

    try:
        try:
            code = _main(argv)
        except KeyboardInterrupt:  # a signal between the command's end and this line
            code = 130
        finally:
            # The work is done: later signals are ignored (so that none ends the interpreter's
            # exit by itself: Python puts the default handlers back as it finalises).
            interrupts.finished()
    except KeyboardInterrupt:  # pragma: no cover - a signal inside the except clause above
        code = 130
    if code == 130:  # stopped by a signal: 130 SIGINT, 143 SIGTERM, 129 SIGHUP
        code = interrupts.exit_code()
    return code


def _main(argv: list[str] | None) -> int:
    # Here, not at the top: it loads numpy, which `from bws_mj import cli` does not.
    from bws_mj.mcap.provenance import source_date_epoch

    try:  # before the libraries load: numpy's f2py also reads it and fails with a traceback
        source_date_epoch()
    except BwsError as exc:
        print(f"bws: error: {exc}", file=sys.stderr)
        return exc.exit_code
    try:
        parser = build_parser()
    except (ImportError, RuntimeError, AttributeError, OSError) as exc:
        # A library failing to load (MuJoCo reads MUJOCO_GL at import) is the set-up's fault.
        gl = None if _GL_DISABLED_BY_BWS else os.environ.get("MUJOCO_GL")
        hint = (f" MUJOCO_GL={gl!r} is set: valid values are egl, osmesa, glfw, or unset it"
                f" (see README, offscreen GL)." if gl else "")
        print(f"bws: error: could not load the simulation libraries: {exc}.{hint}", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    args.argv = ["bws", *(sys.argv[1:] if argv is None else argv)]  # recorded in run.mcap
    if getattr(args, "deterministic", False):
        # Here, not at the top: it loads numpy, which `from bws_mj import cli` does not.
        from bws_mj.mcap.provenance import set_deterministic

        set_deterministic(True)
    # Here, not at the top: `from bws_mj import cli` loads only what the parser needs.
    from bws_mj.interrupts import started

    started()
    try:
        return int(args.run(args) or 0)
    except BwsError as exc:
        print(f"bws {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"bws {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into a reader that stopped (e.g. `| head`)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":  # pragma: no cover
    console()
