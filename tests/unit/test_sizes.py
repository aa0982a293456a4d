"""Small files and functions: no source file over 600 lines, no function over 80."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MAX_FILE, MAX_FUNCTION = 600, 80
EXEMPT: set[tuple[str, str]] = set()  # (file, function) allowed past the limit: none


def _sources() -> list[Path]:
    return sorted(
        p
        for pkg in ("roburoc_driver", "firmware_emulator", "cli", "tests")
        for p in (ROOT / pkg).rglob("*.py")
    )


def test_no_file_over_600_lines():
    long = [
        f"{p.relative_to(ROOT)}: {n}"
        for p in _sources()
        if (n := len(p.read_text().splitlines())) > MAX_FILE
    ]
    assert not long


def test_no_function_over_80_lines():
    long = []
    for p in _sources():
        rel = str(p.relative_to(ROOT))
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION and (rel, node.name) not in EXEMPT:
                    long.append(f"{rel}:{node.lineno} {node.name}: {n}")
    assert not long
