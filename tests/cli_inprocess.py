"""The `bws` command run in this process (``bws_mj.cli.main``), for tests that read what
it prints: faster than a subprocess (``tests.conftest.run_bws``), and the code it runs is
the worktree's."""

from __future__ import annotations

from bws_mj.cli import main


def bws(capsys, *argv: str) -> tuple[int, str, str]:
    """Returns (exit code, stdout, stderr) of ``bws *argv`` (argparse's exit 2 included)."""
    try:
        code = main(list(argv))
    except SystemExit as exc:  # argparse's exit 2
        code = int(exc.code or 0)
    cap = capsys.readouterr()
    return code, cap.out, cap.err
