"""Subcommands of ``acdc-edge``. Each ``add_*`` fills its parser and returns its runner."""

from __future__ import annotations


