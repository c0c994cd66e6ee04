"""The words of a mistake a user can make: `UserError` carries a sentence that names the
file, the variable and the value, and `closest` the valid names nearest a misspelt one.

Raised where the file and the variable are known (loading an FMU, reading a name map,
looking a variable up, checking a run's arguments); the command line prints the sentence
alone, after `cosim: `, and exits with 2.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable
from pathlib import Path


class UserError(ValueError):
    """A mistake in what the user gave (a file, a name, a value), in words."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class UnknownName(UserError, KeyError):
    """A variable (or column, or key) that is not there; also a KeyError for the callers
    that look names up, without KeyError's quotes around the words."""


def where_raised(exc: BaseException) -> tuple[str, int]:
    """(file, line) where exc was raised: the innermost frame of its traceback."""
    tb = exc.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    return (tb.tb_frame.f_code.co_filename, tb.tb_lineno) if tb is not None else ("", 0)


def unforeseen(exc: BaseException, what: str = "the command") -> str:
    """The words for a problem no check of this project foresaw: where it happened, not the
    library's text (which would not speak of what the user gave)."""
    filename, line = where_raised(exc)
    place = f" (raised at {Path(filename).name}:{line})" if filename else ""
    return (f"{what} stopped on a problem none of its checks foresaw{place}; this is a fault "
            "of cosim, not of what was given: please report it with the command line")


def in_words(exc: BaseException, what: str = "the command") -> str:
    """A problem said in words: a UserError's sentence; a system error's reason (and file);
    a time-out as such; anything else as unforeseen."""
    if isinstance(exc, UserError):
        return str(exc)
    if isinstance(exc, TimeoutError):
        return "no answer within the time allowed"
    if isinstance(exc, OSError):
        where = f"{exc.filename}: " if exc.filename else ""
        return f"{where}{exc.strerror or 'the system refused it'}"
    return unforeseen(exc, what)


def check_positive(what: str, value: float | None) -> None:
    """UserError 'WHAT = VALUE must be > 0' unless value is None or a finite number > 0 (a
    step size, a stop time, a voltage limit, a timeout)."""
    if value is not None and not (value > 0 and math.isfinite(value)):
        raise UserError(f"{what} = {value!r} must be > 0")


def closest(name: str, candidates: Iterable[str], n: int = 3, cutoff: float = 0.6) -> list[str]:
    """The valid names nearest `name` (difflib's ratio of at least `cutoff`), best first; the
    names that differ only by case come first."""
    pool = sorted(set(candidates))
    same_case = [c for c in pool if c.lower() == name.lower() and c != name]
    matcher = difflib.SequenceMatcher(b=name)
    scored = []
    for c in pool:
        matcher.set_seq1(c)
        if matcher.real_quick_ratio() >= cutoff and matcher.quick_ratio() >= cutoff and \
                (ratio := matcher.ratio()) >= cutoff:
            scored.append((-ratio, c))  # best first, ties in alphabetical order
    near = [c for _, c in sorted(scored)]
    return [*same_case, *(c for c in near if c not in same_case)][:n]


def did_you_mean(name: str, candidates: Iterable[str], cutoff: float = 0.6) -> str:
    """' (did you mean 'theta1'?)' or '' when no valid name is near (closest's cutoff)."""
    near = closest(name, candidates, cutoff=cutoff)
    if not near:
        return ""
    words = [repr(c) for c in near]
    listed = words[0] if len(words) == 1 else f"{', '.join(words[:-1])} or {words[-1]}"
    return f" (did you mean {listed}?)"
