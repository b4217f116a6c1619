"""Subcommands of ``bws``; see :mod:`bws_mj.cli`."""
