"""The docs run as written: every ```sh and ```python block of README.md and docs/**/*.md
runs, in a scratch copy of the checkout (its tracked and untracked files, the session's
FMU as build/CatheterVessel.fmu), with `python` the test's interpreter, and must exit 0
and leave no file that git would show (build/ and out/ are git-ignored).

A comment on the line before a block changes that:
    <!-- doc-test: skip REASON -->   not run (it needs what a test cannot have: REASON)
    <!-- doc-test: slow -->          run in the whole suite only (minutes)
    <!-- doc-test: file NAME -->     (a block of any language) written to NAME in the
                                     scratch copy before the blocks of its file run
"""
import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from fmu_util import ROOT

DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
RUN = {"sh": "bash", "python": "python"}
BLOCK = re.compile(r"(?:^[ ]*<!--\s*doc-test:\s*(\w+)\s*(.*?)\s*-->\n)?^([ ]*)```(\w*)\n(.*?)^\3```$",
                   re.M | re.S)


def blocks(path: Path) -> list:
    """[(line, language, code, directive, argument)] of a markdown file (a block in a list
    item, indented, dedented)."""
    text = path.read_text()
    return [(text[:m.start(4)].count("\n") + 1, m.group(4), textwrap.dedent(m.group(5)),
             m.group(1), m.group(2)) for m in BLOCK.finditer(text)]


def cases() -> list:
    out = []
    for doc in DOCS:
        for line, lang, code, directive, arg in blocks(doc):
            if lang not in RUN:
                continue
            marks = ([pytest.mark.skip(reason=arg)] if directive == "skip" else
                     [pytest.mark.slow] if directive == "slow" else [])
            out.append(pytest.param(doc, line, lang, code, marks=marks,
                                    id=f"{doc.relative_to(ROOT)}:{line}"))
    return out


@pytest.fixture(scope="session")
def scratch(tmp_path_factory, fmu):
    """A copy of the checkout as git sees it, a git repository of its own (to see what
    a block leaves), with the session's FMU where the docs expect it."""
    root = tmp_path_factory.mktemp("docs") / "checkout"
    files = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                           cwd=ROOT, capture_output=True, text=True, check=True).stdout
    for rel in filter(None, files.split("\0")):
        if (ROOT / rel).is_file():
            (root / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / rel, root / rel)
    (root / "build").mkdir(exist_ok=True)
    shutil.copy(fmu, root / "build" / "CatheterVessel.fmu")
    for cmd in (["init", "-q"], ["add", "-A"],
                ["-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "docs"]):
        subprocess.run(["git", *cmd], cwd=root, check=True, capture_output=True)
    return root


def left_behind(root: Path) -> list:
    p = subprocess.run(["git", "status", "--porcelain", "--untracked-files=all"], cwd=root,
                       capture_output=True, text=True, check=True)
    return [ln[3:] for ln in p.stdout.splitlines() if ln.startswith("??")]


def write_files(doc: Path, root: Path) -> None:
    for _, _, code, directive, arg in blocks(doc):
        if directive == "file":
            (root / arg).write_text(code)


@pytest.mark.parametrize("doc, line, lang, code", cases())
def test_doc_block_runs_as_written(scratch, tmp_path, doc, line, lang, code):
    write_files(doc, scratch)
    before = set(left_behind(scratch))
    script = tmp_path / ("block.py" if lang == "python" else "block.sh")
    script.write_text(code if lang == "python" else "set -euo pipefail\n" + code)
    env = {k: v for k, v in os.environ.items() if not k.startswith("CATHETER_VESSEL_")}
    env.update(PATH=f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}",
               PYTHONPATH=f"{scratch}{os.pathsep}{scratch / 'fmu_src'}")
    p = subprocess.run([sys.executable if lang == "python" else "bash", str(script)],
                       cwd=scratch, env=env, capture_output=True, text=True, timeout=1800)
    where = f"{doc.relative_to(ROOT)}:{line}"
    assert p.returncode == 0, f"{where} exited {p.returncode}\n{p.stdout[-2000:]}\n{p.stderr[-3000:]}"
    new = sorted(set(left_behind(scratch)) - before)
    assert not new, f"{where} leaves files in the checkout: {new[:10]}"


def test_every_block_runs_or_says_why_not():
    """A skipped block names its reason; every directive is one of the three."""
    for doc in DOCS:
        for line, lang, _, directive, arg in blocks(doc):
            assert directive in (None, "skip", "slow", "file"), f"{doc}:{line}: {directive}"
            if directive in ("skip", "file"):
                assert arg, f"{doc}:{line}: doc-test: {directive} without its argument"


def quick_start() -> list:
    text = (ROOT / "README.md").read_text()
    section = text.split("## Quick start", 1)[1]
    return re.search(r"^```sh\n(.*?)^```$", section, re.M | re.S).group(1).splitlines()


def test_quick_start_is_two_commands_the_second_the_readme_suite():
    setup, tests = quick_start()
    assert "build_fmu.py" in setup and "harness paper" in setup and "pip install" in setup
    assert tests == '.venv/bin/python -m pytest -q -m "unit or quick"'


def test_ci_runs_the_quick_start_as_readme_writes_it(tmp_path):
    """.ci/run reads its first command from README.md (the same lines as quick_start)."""
    ci = (ROOT / ".ci" / "run").read_text()
    (line,) = [ln for ln in ci.splitlines() if ln.startswith("setup=")]
    p = subprocess.run(["bash", "-c", f"{line}; printf %s \"$setup\""], cwd=ROOT,
                       capture_output=True, text=True, check=True)
    assert p.stdout == quick_start()[0]
    assert 'bash -euo pipefail -c "$setup"' in ci and "pytest -q -m unit --budget" in ci


# ---- README's numbers are those of the files it cites ------------------------------------
NUMBER = r"[-−]?\d+(?:\.\d+)?(?:[eE][-+−]?\d+)?"
BOUND = re.compile(rf"<\s*({NUMBER})\s*([^\s,;:)]+)")


def _float(s: str) -> float:
    return float(s.replace("−", "-"))


def results_rows() -> list:
    """[(figure cell, cited file)] of README's results table (the file is the link in its
    third column)."""
    text = (ROOT / "README.md").read_text()
    table = text.split("## Results", 1)[1].split("\n\n| what |", 1)[1].split("\n\n", 1)[0]
    rows = []
    for line in table.splitlines()[2:]:
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        link = re.search(r"\]\(([^)#]+)", cells[2])
        rows.append((cells[1], ROOT / link.group(1)))
    return rows


def quoted_matches(token: str, numbers: list) -> bool:
    """A number as README writes it is one of the file's, or that one rounded to the
    digits README gives (0.99 for 0.987; 76 for 76.3)."""
    if token in numbers:
        return True
    decimals = len(token.split(".")[1]) if "." in token and "e" not in token.lower() else 0
    if "e" in token.lower():
        mant, exp = token.lower().replace("−", "-").split("e")
        digits = len(mant.split(".")[1]) if "." in mant else 0
        return any(f"{_float(n):.{digits}e}".replace("e-0", "e-").replace("e+0", "e")
                   == f"{float(mant):.{digits}f}e{int(exp)}" for n in numbers)
    return any(round(_float(n), decimals) == _float(token) for n in numbers)


@pytest.mark.parametrize("figure, cited", results_rows(),
                         ids=[f"row{i + 1}" for i in range(len(results_rows()))])
def test_readme_results_quote_the_file_they_cite(figure, cited):
    """Every number in a figure cell is in the cited file (to the digits quoted); a bound
    `< X unit` (a round-off-level figure, whose digits do not reproduce) is met by the
    same bound in the file or by a number of the file within two decades below it."""
    assert cited.is_file(), f"README cites {cited}, which does not exist"
    text = cited.read_text()
    numbers = re.findall(NUMBER, text)
    bounds = {_float(v) for v, _ in BOUND.findall(text)}
    for value, unit in BOUND.findall(figure):   # the file's bound, or a number below it
        bound = _float(value)
        assert bound in bounds or any(bound / 100 <= abs(_float(n)) < bound for n in numbers), \
            f"README: < {value} {unit}; {cited.name} says no < {value} and has no number in " \
            f"[{bound / 100:g}, {bound:g})"
    plain = BOUND.sub("", figure.replace("**", ""))
    missing = [t for t in re.findall(NUMBER, plain) if not quoted_matches(t.lstrip("−-"), numbers)
               and not quoted_matches(t, numbers)]
    assert not missing, f"README quotes {missing}, not in {cited.relative_to(ROOT)}: {figure}"
