"""Every example of the README, in order, against a fresh ``curve serve`` of the shipped model.

The README's ``console`` blocks are transcripts: a ``$ `` line, with the lines that continue it
(after a ``\\`` or inside a quote), is a command, run by bash from the repository root; the lines
up to the next command are what it prints (stdout and stderr, as a terminal shows them). A
``python`` block is run by this interpreter, and the ``text`` block right after it, when there is
one, is what it prints. They run in the README's order against one server, started
as ``make serve`` starts it (the shipped checkpoint, the in-process store, no keys), on a free
port: the README's ``http://127.0.0.1:8000`` is replaced by the server's URL in what runs, and
back in what is printed. Round trips the client measured vary: ``rtt=`` and the latency summary
are not compared. A number is compared to the digits the README prints (a last digit may round
the other way), or within 1e-5 relative for longer ones, so another CPU's last bits still pass.
"""

from __future__ import annotations

import math
import re
import shlex
import subprocess
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from curve_core.cli import discover
from service import errors
from tests.live_server import live_server

ROOT = Path(__file__).resolve().parents[1]
README_URL = "http://127.0.0.1:8000"
SHIPPED = ROOT / "weights" / "curve-v3"
FENCE = re.compile(r"^```(\w*)\n(.*?)^```$", re.MULTILINE | re.DOTALL)
NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")
# What a run measures rather than computes: the round trips.
VARIES = [
    (re.compile(r"rtt=\s*[\d.]+ms"), "rtt=<ms>"),
    (re.compile(r"p50 [\d.]+ ms, p95 [\d.]+ ms, max [\d.]+ ms"), "p50 <ms>, p95 <ms>, max <ms>"),
]
CLIENT_COMMANDS = re.compile(r"(\bcurve (?:replay|loadtest))(?![^\n]*--url)")


@dataclass(frozen=True)
class Example:
    """One command (``shell``) or code block (``python``) and what the README shows it prints."""

    kind: str
    source: str
    expected: str
    line: int  # where it starts in the README, for the failure message


def _complete(command: str) -> bool:
    """Whether bash would run ``command`` as it stands: no ``\\`` at its end, no open quote."""
    if command.endswith("\\"):
        return False
    try:
        shlex.split(command)
    except ValueError:  # "No closing quotation": a quoted argument goes on to the next line
        return False
    return True


def _console(body: str, line: int) -> Iterator[Example]:
    lines = body.splitlines()
    k = 0
    while k < len(lines):
        assert lines[k].startswith("$ "), f"README.md:{line + k}: a console block opens with $"
        start, command = k, [lines[k][2:]]
        while not _complete("\n".join(command)):
            k += 1
            command.append(lines[k])
        k += 1
        output = []
        while k < len(lines) and not lines[k].startswith("$ "):
            output.append(lines[k])
            k += 1
        while output and not output[-1]:  # the blank line before the next command
            output.pop()
        yield Example("shell", "\n".join(command), "\n".join(output), line + start)


def readme_examples(text: str) -> list[Example]:
    """The console commands and python blocks of ``text``, in order, with their outputs."""
    blocks = list(FENCE.finditer(text))
    examples: list[Example] = []
    for k, block in enumerate(blocks):
        kind, body = block.group(1), block.group(2)
        line = text.count("\n", 0, block.start()) + 2  # the block's first line
        if kind == "console":
            examples.extend(_console(body, line))
        elif kind == "python":
            follows = blocks[k + 1] if k + 1 < len(blocks) else None
            between = text[block.end() : follows.start()] if follows else ""
            shown = follows is not None and follows.group(1) == "text" and "```" not in between
            expected = follows.group(2).rstrip("\n") if shown and follows else ""
            examples.append(Example("python", body, expected, line))
    return examples


def _normalised(text: str) -> str:
    for pattern, replacement in VARIES:
        text = pattern.sub(replacement, text)
    return "\n".join(line.rstrip() for line in text.strip("\n").splitlines())


def _tolerance(shown: str) -> float:
    decimals = len(shown.split(".")[1].split("e")[0].split("E")[0]) if "." in shown else 0
    return max(1e-5 * abs(float(shown)), 10.0**-decimals)


def same_output(expected: str, actual: str) -> bool:
    """Equal text, and numbers equal to the precision shown (integers exactly)."""
    expected, actual = _normalised(expected), _normalised(actual)
    if NUMBER.split(expected) != NUMBER.split(actual):
        return False
    pairs = zip(NUMBER.findall(expected), NUMBER.findall(actual), strict=True)
    for shown, got in pairs:
        exact = not any(c in shown for c in ".eE")
        if exact and shown != got:
            return False
        if not exact and not math.isclose(float(shown), float(got), abs_tol=_tolerance(shown)):
            return False
    return True


def run_example(example: Example, url: str) -> str:
    """What ``example`` prints (stdout and stderr) when run against the server at ``url``."""
    source = example.source.replace(README_URL, url)
    if example.kind == "python":
        argv = [sys.executable, "-c", source]
    else:  # the client commands' --url defaults to the README's server
        argv = ["bash", "-c", CLIENT_COMMANDS.sub(rf"\1 --url {url}", source)]
    done = subprocess.run(
        argv, cwd=ROOT, capture_output=True, text=True, timeout=120, check=False
    )  # fmt: skip
    assert done.returncode == 0, f"README.md:{example.line} exited {done.returncode}: {done.stderr}"
    return (done.stdout + done.stderr).replace(url, README_URL)


def test_the_comparison_allows_the_shown_precision_only() -> None:
    assert same_output("p=0.0151  rtt=51.8ms", "p=0.0152  rtt=3.1ms")
    assert not same_output("p=0.0151", "p=0.0153")
    assert same_output('{"p":0.011574416421353817}', '{"p":0.011574416421360001}')
    assert not same_output('{"p":0.011574416421353817}', '{"p":0.011576}')
    assert not same_output("5 nodes 15 edges", "5 nodes 16 edges")
    assert not same_output("curve_frames_total 12.0", "curve_frames_total 13.0")
    assert not same_output("HTTP/1.1 409 Conflict", "HTTP/1.1 422 Unprocessable")


def test_the_readme_has_its_examples() -> None:
    examples = readme_examples((ROOT / "README.md").read_text())
    commands = [e.source for e in examples if e.kind == "shell"]
    assert any(c.startswith("curl ") for c in commands)
    assert any(c.startswith(".venv/bin/curve replay") for c in commands)
    assert any(e.kind == "python" and e.expected for e in examples)
    # Each example shows what it prints, but a command that prints nothing.
    for example in examples:
        assert example.expected or example.kind == "shell", f"README.md:{example.line}"


SERVE_EXTRAS = {"serve", "client"}  # what `make serve` installs (requirements/serve.lock)


def command_table() -> str:
    """The README's command list, from the commands themselves (``curve --help``'s lines)."""
    rows = ["| command | what it does | installed by |", "| --- | --- | --- |"]
    for command in sorted(discover(), key=lambda c: c.name):
        needs = "`make serve`" if set(command.extras) <= SERVE_EXTRAS else "`make test`"
        rows.append(f"| `curve {command.name}` | {command.help} | {needs} |")
    return "\n".join(rows)


def error_table() -> str:
    """The README's error list, from every problem kind the service defines."""
    kinds = [v for v in vars(errors).values() if isinstance(v, errors.ProblemKind)]
    rows = ["| `type` (`urn:curve:problem:…`) | status | title |", "| --- | --- | --- |"]
    for kind in sorted(kinds, key=lambda k: (k.status, k.slug)):
        rows.append(f"| `{kind.slug}` | {kind.status} | {kind.title} |")
    return "\n".join(rows)


def _block(text: str, name: str) -> str:
    start, end = f"<!-- {name}:start -->\n", f"\n<!-- {name}:end -->"
    assert start in text and end in text, f"README.md has no {name} block"
    return text.split(start, 1)[1].split(end, 1)[0]


@pytest.mark.parametrize(("name", "render"), [("commands", command_table), ("errors", error_table)])
def test_the_readmes_lists_are_the_codes(name: str, render: Callable[[], str]) -> None:
    shown, wanted = _block((ROOT / "README.md").read_text(), name), render()
    assert shown == wanted, f"README.md's {name} block is stale; it should read:\n{wanted}"


@pytest.mark.slow
def test_every_readme_example_prints_what_the_readme_shows() -> None:
    """As a newcomer runs them: in order, on one fresh server of the shipped model."""
    examples = readme_examples((ROOT / "README.md").read_text())
    with live_server(SHIPPED) as url:
        for example in examples:
            actual = run_example(example, url)
            assert same_output(example.expected, actual), (
                f"README.md:{example.line}: {example.source}\n"
                f"--- the README shows\n{example.expected}\n--- it printed\n{actual}"
            )
