"""Automatic checks for the notebooks' exercises.

Every exercise in the course follows one pattern::

    answer = None          # the student's cell: replace None with your answer
    passed = check_exercise("2.1 boundary length", answer, checker)

Assign the result (``passed = ...``): under nbval a trailing ``;`` does not
hide a cell's value, so a bare call would store ``True``/``False`` as output.

``checker(answer)`` raises ``AssertionError`` with a helpful message when the
answer is wrong.  The check prints one line ("not attempted yet", "correct" or
what is wrong) and returns a bool; it never raises, so a notebook run with
unanswered exercises still completes.
"""
from __future__ import annotations

__all__ = ["check_exercise"]


def check_exercise(title: str, answer, checker) -> bool:
    """Check a student's answer and print a one-line verdict.

    Parameters
    ----------
    title : str
        Shown in the verdict, e.g. ``"Exercise 1"``.
    answer : object
        The student's answer; ``None`` or ``...`` means not attempted.
    checker : callable
        ``checker(answer)`` returns normally when the answer is right and
        raises ``AssertionError(message)`` otherwise.

    Returns
    -------
    bool
        True when the answer passed.
    """
    if answer is None or answer is Ellipsis:
        print(f"[{title}] not attempted yet: replace None with your answer and re-run this cell.")
        return False
    try:
        checker(answer)
    except AssertionError as err:
        print(f"[{title}] not quite: {err}")
        return False
    except Exception as err:  # a crash in the student's code is feedback, not a failed run
        print(f"[{title}] your answer raised {type(err).__name__}: {err}")
        return False
    print(f"[{title}] correct!")
    return True
