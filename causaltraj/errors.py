"""Errors a user can fix from the command line (a missing data folder, a taken run name, a monitor
the task never logs): the console script prints their message, without a traceback, and exits 2."""

from __future__ import annotations


class UserError(Exception):
    """Base class: the message says what is wrong and what to do; no traceback is needed."""


class SettingsMismatchError(UserError, ValueError):
    """A run folder holds a run made with other settings than the command asks for: reusing its
    results would report them as this command's."""
