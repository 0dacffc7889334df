"""The course speaks of the method and the code, not of how the project was built.

Notebook markdown and the README's text are searched for words that belong to project
tracking ("issue", "milestone", "last run", "coming next", ...). Code cells and the README's
code blocks are not searched: ``# NBVAL_IGNORE_OUTPUT`` and file names are fine there.
"""
import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))

#: Phrases of development history; matched case-insensitively on word boundaries.
HISTORY = ("issue", "issues", "milestone", "milestones", "last run", "earlier network",
           "earlier chair network", "earlier mug network", "coming next", "built in this",
           "this session", "sprint", "ticket", "todo", "will be added", "not yet implemented")
PATTERN = re.compile(r"\b(" + "|".join(re.escape(w) for w in HISTORY) + r")\b", re.IGNORECASE)


def history_words(text: str) -> list:
    """The history phrases in ``text``, each with a little context."""
    return [text[max(0, m.start() - 40):m.end() + 40].replace("\n", " ") for m in PATTERN.finditer(text)]


def _without_code_blocks(markdown: str) -> str:
    return re.sub(r"```.*?```", "", markdown, flags=re.DOTALL)


def test_the_check_finds_history_words():
    assert history_words("Notebooks 04-09 are coming next.") != []
    assert history_words("The network shipped when this notebook was last run.") != []
    assert history_words("See issue 12.") != []
    assert history_words("The joint network connects the legs to the seat.") == []
    assert history_words("```\nissue\n```") != []            # the helper itself does not skip code
    assert history_words(_without_code_blocks("text\n```\nissue\n```\n")) == []


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_markdown_has_no_history_words(path):
    cells = json.loads(path.read_text())["cells"]
    found = [(i, hit) for i, cell in enumerate(cells) if cell["cell_type"] == "markdown"
             for hit in history_words(_without_code_blocks("".join(cell["source"])))]
    assert found == [], f"{path.name}: development-history wording in markdown cells {found}"


def test_readme_text_has_no_history_words():
    text = _without_code_blocks((ROOT / "README.md").read_text())
    assert history_words(text) == []


def test_there_are_notebooks_to_check():
    assert len(NOTEBOOKS) >= 10


AUTHORS_CODE = re.compile(r"authors'?\s+(public\s+)?(research\s+)?(code|implementation|setup|repository)", re.IGNORECASE)


def test_the_check_for_sources_finds_an_unsourced_claim():
    assert AUTHORS_CODE.search("as in the authors' code.")
    assert AUTHORS_CODE.search("the authors' public\ncode multiplies")
    assert not AUTHORS_CODE.search("the paper's authors repeat bar-back chairs")


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_claims_about_the_authors_code_cite_their_repository(path):
    cells = json.loads(path.read_text())["cells"]
    unsourced = [i for i, cell in enumerate(cells) if cell["cell_type"] == "markdown"
                 and AUTHORS_CODE.search("".join(cell["source"]))
                 and "kangxue/COALESCE" not in "".join(cell["source"])]
    assert unsourced == [], f"{path.name}: cells {unsourced} speak of the authors' code without citing kangxue/COALESCE"
