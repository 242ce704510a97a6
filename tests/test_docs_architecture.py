"""docs/architecture.md and the package docstrings name every module that exists, each in its own folder."""

import ast
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "rgbdpose"


def _tree() -> list[str]:
    """The lines of architecture.md's first code block, the drawing of the package."""
    text = (REPO / "docs" / "architecture.md").read_text()
    return text.split("```", 2)[1].splitlines()[1:]


def _sections(lines: list[str]) -> dict[str, str]:
    """Each folder the drawing names ("rgbdpose/regression/", then "rgbdpose/regression/ridge/") -> its text:
    its header line and every line below it indented further."""
    out, stack = {}, []  # stack: (indent, folder) of the headers above the current line
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        indent = len(line) - len(line.lstrip())
        token = line.split()[0]
        if not token.endswith("/") or (indent and not stack):
            continue
        while stack and stack[-1][0] >= indent:
            stack.pop()
        folder = (stack[-1][1] if stack else "") + token
        stack.append((indent, folder))
        body = [line]
        for later in lines[i + 1:]:
            if later.strip() and len(later) - len(later.lstrip()) <= indent:
                break
            body.append(later)
        out[folder] = "\n".join(body)
    return out


def test_the_drawing_names_every_module_in_its_folder():
    sections = _sections(_tree())
    missing = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.name == "__init__.py" or "__pycache__" in path.parts:
            continue
        folder = path.parent.relative_to(REPO).as_posix() + "/"
        if not re.search(rf"(?<![\w/.]){re.escape(path.name)}\b", sections.get(folder, "")):
            missing.append(f"{path.relative_to(REPO)} (not under {folder})")
    assert not missing, "docs/architecture.md does not draw: " + ", ".join(missing)


def test_the_regression_docstring_names_every_module_and_subpackage():
    init = PACKAGE / "regression" / "__init__.py"
    doc = ast.get_docstring(ast.parse(init.read_text()))
    children = sorted(p.stem if p.is_file() else p.name + "/" for p in init.parent.iterdir()
                      if (p.suffix == ".py" and p.name != "__init__.py") or (p / "__init__.py").exists())
    assert len(children) >= 10
    missing = [c for c in children if f"``{c}``" not in doc]
    assert not missing, f"rgbdpose/regression/__init__.py's docstring does not name {missing}"


def test_the_package_docstring_names_only_subpackages_that_exist():
    doc = ast.get_docstring(ast.parse((PACKAGE / "__init__.py").read_text()))
    named = set(re.findall(r"``([^`]+)``", doc))
    words = {w for n in named for w in re.split(r"\W+", n) if w}
    subpackages = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").exists()}
    assert words, "the package docstring names no subpackage"
    assert words <= subpackages, f"rgbdpose/__init__.py names {sorted(words - subpackages)}, not a subpackage"
