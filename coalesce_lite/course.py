"""The student edition of the course notebooks: the same notebooks without the solutions.

Every exercise in ``notebooks/`` is a task (markdown), the student's cells and a check
(code cells tagged ``exercise``), then a collapsed solution and the check passing on it
(code cells tagged ``solution``). :func:`student_edition` writes a copy of the notebooks
for a class: the ``solution`` cells removed, the stored outputs of the ``exercise`` cells
cleared (so nothing shows an answer before the student runs the cell), everything else as
it is. The full edition in ``notebooks/`` is what ``pytest --nbval`` checks.

``coalesce-lite student-edition OUT`` runs it from the command line.

>>> from coalesce_lite.course import student_edition
>>> written = student_edition("notebooks", "student")       # doctest: +SKIP
>>> [p.name for p in written][:2]                          # doctest: +SKIP
['00_welcome.ipynb', '01_procedural_shapes.ipynb']
"""
from __future__ import annotations

import json
from pathlib import Path

__all__ = ["SOLUTION_TAG", "EXERCISE_TAG", "student_notebook", "student_edition"]

#: Cell tag of a solution and of the check run on it: left out of the student edition.
SOLUTION_TAG = "solution"
#: Cell tag of the student's cells and of the exercise's check: kept, outputs cleared.
EXERCISE_TAG = "exercise"


def _tags(cell) -> list:
    return list(cell.get("metadata", {}).get("tags", []))


def student_notebook(notebook: dict) -> dict:
    """The student edition of one notebook (``nbformat`` JSON as a dict); the input is not changed.

    Parameters
    ----------
    notebook : dict
        A notebook as ``json.load`` reads an ``.ipynb`` file.

    Returns
    -------
    dict
        The same notebook without the cells tagged :data:`SOLUTION_TAG`, with the outputs and
        execution counts of the cells tagged :data:`EXERCISE_TAG` cleared.

    Raises
    ------
    ValueError
        Not a notebook (no ``cells`` list), or a notebook that has exercise cells but no
        solution cells (its tags are incomplete: the edition would still hold answers).
    """
    if not isinstance(notebook, dict) or not isinstance(notebook.get("cells"), list):
        raise ValueError("not a notebook: expected a dict with a 'cells' list")
    cells = []
    n_exercise = n_solution = 0
    for cell in notebook["cells"]:
        tags = _tags(cell)
        if SOLUTION_TAG in tags:
            n_solution += 1
            continue
        cell = json.loads(json.dumps(cell))          # a deep copy, plain JSON
        if EXERCISE_TAG in tags and cell.get("cell_type") == "code":
            n_exercise += 1
            cell["outputs"] = []
            cell["execution_count"] = None
            cell.get("metadata", {}).pop("execution", None)
        cells.append(cell)
    if n_exercise and not n_solution:
        raise ValueError("the notebook has exercise cells but no cell tagged 'solution': "
                         "its solutions would be handed out")
    out = dict(notebook)
    out["cells"] = cells
    return out


def student_edition(source="notebooks", out="student", *, overwrite: bool = False) -> list:
    """Write the student edition of every notebook in ``source`` to the folder ``out``.

    Parameters
    ----------
    source : str or Path, default "notebooks"
        The folder of the course notebooks (``NN_*.ipynb``).
    out : str or Path, default "student"
        The folder to write; created if missing. Any other files of ``source`` (the
        sanitize file, pictures) are not copied.
    overwrite : bool, default False
        Replace notebooks that ``out`` already holds.

    Returns
    -------
    list of Path
        The notebooks written, in order.

    Raises
    ------
    ValueError
        ``source`` holds no notebooks, ``out`` is ``source`` itself, ``out`` already holds one
        of the notebooks and ``overwrite`` is False, or a notebook cannot be read.
    """
    from data_gen.io import atomic_write

    source, out = Path(source), Path(out)
    paths = sorted(source.glob("[0-9]*.ipynb"))
    if not paths:
        raise ValueError(f"no course notebooks (NN_*.ipynb) in {str(source)!r}")
    if out.resolve() == source.resolve():
        raise ValueError("the student edition must go to another folder than the notebooks")
    clash = [p.name for p in paths if (out / p.name).exists()]
    if clash and not overwrite:
        raise ValueError(f"{str(out)!r} already holds {clash[0]!r} (and {len(clash) - 1} more): "
                         "pass overwrite=True (--overwrite) to replace them")
    editions = []
    for path in paths:
        try:
            notebook = json.loads(path.read_text())
        except (OSError, ValueError) as err:
            raise ValueError(f"cannot read {str(path)!r}: {err}") from None
        try:
            editions.append(student_notebook(notebook))
        except ValueError as err:
            raise ValueError(f"{path.name}: {err}") from None
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for path, edition in zip(paths, editions):
        data = (json.dumps(edition, indent=1, ensure_ascii=False) + "\n").encode("utf-8")
        atomic_write(out / path.name, lambda f, data=data: f.write(data))
        written.append(out / path.name)
    return written
