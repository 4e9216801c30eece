"""Imports every command module so each registers itself on the typer app."""

from __future__ import annotations
