"""The student edition of the notebooks (coalesce_lite.course, coalesce-lite student-edition)."""
import json
from pathlib import Path

import pytest

from coalesce_lite.cli import main
from coalesce_lite.course import student_edition, student_notebook

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"


def _tagged(cell, tag):
    return tag in cell.get("metadata", {}).get("tags", [])


def test_every_exercise_has_its_solution_tagged():
    for path in sorted(NOTEBOOKS.glob("[0-9]*.ipynb")):
        cells = json.loads(path.read_text())["cells"]
        hidden = [i for i, c in enumerate(cells) if c.get("metadata", {}).get("jupyter", {}).get("source_hidden")]
        assert hidden, f"{path.name} has no collapsed solution"
        assert all(_tagged(cells[i], "solution") for i in hidden), path.name
        # the check that runs on the solution is part of it
        assert all(_tagged(cells[i + 1], "solution") for i in hidden), path.name
        assert any(_tagged(c, "exercise") for c in cells), path.name


def test_student_edition_drops_solutions_and_clears_exercise_outputs(tmp_path):
    written = student_edition(NOTEBOOKS, tmp_path / "student")
    full = sorted(NOTEBOOKS.glob("[0-9]*.ipynb"))
    assert [p.name for p in written] == [p.name for p in full]
    for path, original in zip(written, full):
        cells = json.loads(path.read_text())["cells"]
        before = json.loads(original.read_text())["cells"]
        assert not any(_tagged(c, "solution") for c in cells)
        assert len(cells) == sum(not _tagged(c, "solution") for c in before)
        exercises = [c for c in cells if _tagged(c, "exercise")]
        assert exercises and all(c["outputs"] == [] and c["execution_count"] is None for c in exercises)
        # the teaching cells keep their outputs
        assert sum(bool(c.get("outputs")) for c in cells) > 0
    with pytest.raises(ValueError, match="already holds"):
        student_edition(NOTEBOOKS, tmp_path / "student")
    assert len(student_edition(NOTEBOOKS, tmp_path / "student", overwrite=True)) == len(full)


def test_a_notebook_whose_solutions_are_not_tagged_is_refused():
    nb = {"cells": [{"cell_type": "code", "source": "answer = None", "metadata": {"tags": ["exercise"]},
                     "outputs": [], "execution_count": 1},
                    {"cell_type": "code", "source": "answer = 42", "metadata": {}, "outputs": [],
                     "execution_count": 2}]}
    with pytest.raises(ValueError, match="no cell tagged 'solution'"):
        student_notebook(nb)
    nb["cells"][1]["metadata"]["tags"] = ["solution"]
    assert [c["source"] for c in student_notebook(nb)["cells"]] == ["answer = None"]
    assert nb["cells"][1]["source"] == "answer = 42"          # the input is not changed


def test_bad_folders(tmp_path):
    with pytest.raises(ValueError, match="no course notebooks"):
        student_edition(tmp_path, tmp_path / "out")
    with pytest.raises(ValueError, match="another folder"):
        student_edition(NOTEBOOKS, NOTEBOOKS)


def test_the_command(tmp_path, capsys):
    assert main(["student-edition", str(tmp_path / "class"), "--notebooks", str(NOTEBOOKS)]) == 0
    assert "without solutions" in capsys.readouterr().out
    assert main(["student-edition", str(tmp_path / "class"), "--notebooks", str(NOTEBOOKS)]) == 2


def test_the_student_edition_of_notebook_02_runs_with_the_exercises_unanswered(tmp_path):
    """Top to bottom, from the notebooks folder, every check printing 'not attempted yet'."""
    import nbformat
    from nbclient import NotebookClient

    student_edition(NOTEBOOKS, tmp_path)
    nb = nbformat.read(tmp_path / "02_erosion.ipynb", as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(NOTEBOOKS)}}).execute()
    printed = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert printed.count("not attempted yet") == 3
