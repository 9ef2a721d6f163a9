"""``curve``'s errors: one line naming the fix and status 2, never a traceback.

The serve install (``make serve``: ``requirements/serve.lock``, the serve and client extras, no
train, plot or dev ones) is reproduced without a second virtualenv: a site directory of links to
this one's packages, less every distribution that ``dev.lock`` has and ``serve.lock`` has not, on
the path of an interpreter started without its own site-packages (``python -S``). The same less
httpx is ``pip install 'curve-risk[serve]'``, without the client.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import sysconfig
from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path

import pytest

from curve_core.cli import HelpFormatter, build_parser, discover, main

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = sorted(c.name for c in discover())


def lock_names(path: Path) -> set[str]:
    names = set()
    for line in path.read_text().splitlines():
        match = re.match(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==", line)
        if match:
            names.add(re.sub(r"[-_.]+", "-", match.group(1)).lower())
    return names


def _top_level(name: str) -> set[str]:
    """The entries of site-packages that distribution ``name`` installed."""
    try:
        files = distribution(name).files or []
    except PackageNotFoundError:
        return set()
    return {f.parts[0] for f in files if f.parts and f.parts[0] != ".."}


def _site_without(site: Path, hidden: set[str]) -> Path:
    """``site``: links to this virtualenv's site-packages less the distributions ``hidden``."""
    leave_out = set().union(*(_top_level(name) for name in hidden))
    packages = Path(sysconfig.get_paths()["purelib"])
    for entry in packages.iterdir():
        if entry.name not in leave_out:
            (site / entry.name).symlink_to(entry)
    return site


def _serve_lock_leaves_out() -> set[str]:
    requirements = ROOT / "requirements"
    hidden = lock_names(requirements / "dev.lock") - lock_names(requirements / "serve.lock")
    assert {"scikit-learn", "tqdm", "matplotlib"} <= hidden
    assert "httpx" not in hidden, "make serve must install the client (the README's replay)"
    return hidden


@pytest.fixture(scope="module")
def serve_site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """This virtualenv's site-packages as ``make serve`` installs it (see the module docstring)."""
    return _site_without(tmp_path_factory.mktemp("serve-site"), _serve_lock_leaves_out())


@pytest.fixture(scope="module")
def serve_only_site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The serve extra without the client one: ``pip install 'curve-risk[serve]'``."""
    hidden = _serve_lock_leaves_out() | {"httpx", "httpcore"}
    return _site_without(tmp_path_factory.mktemp("serve-only-site"), hidden)


def run_serve_install(site: Path, argvs: list[list[str]]) -> list[dict[str, object]]:
    """``curve ARGV`` for each of ``argvs`` in one serve-install interpreter: status, outputs."""
    code = (
        "import contextlib, io, json, sys\n"
        "from curve_core.cli import main\n"
        "results = []\n"
        "for argv in json.loads(sys.argv[1]):\n"
        "    out, err = io.StringIO(), io.StringIO()\n"
        "    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):\n"
        "        try:\n"
        "            status = main(argv)\n"
        "        except SystemExit as exit:\n"
        "            status = exit.code\n"
        "        except BaseException as exc:\n"
        "            import traceback; traceback.print_exc(file=err); status = 'raised'\n"
        "    results.append({'argv': argv, 'status': status, 'out': out.getvalue(),\n"
        "                    'err': err.getvalue()})\n"
        "print(json.dumps(results))\n"
    )
    done = subprocess.run(
        [sys.executable, "-S", "-c", code, json.dumps(argvs)],
        cwd=ROOT,
        env={"PYTHONPATH": f"{site}:{ROOT}", "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.splitlines()[-1])


def _check_help_or_one_line(results: dict[str, dict[str, object]]) -> None:
    """Each result is a help text (status 0) or one line and status 2; never a traceback."""
    for key, result in results.items():
        err = str(result["err"])
        assert "Traceback" not in err, (key, err)
        if result["status"] == 0:
            assert str(result["out"]).startswith("usage: curve "), key
            continue
        assert result["status"] == 2, (key, result)
        (line,) = err.splitlines()  # one line
        assert line.startswith(f"curve {key.split()[0]}: error: "), line


def _check_needs(results: dict[str, dict[str, object]], needs: dict[str, str]) -> None:
    for key, extra in needs.items():
        err = str(results[key]["err"])
        assert results[key]["status"] == 2, key
        assert f"needs the {extra}" in err or f" and {extra} extras" in err, results[key]
        assert "make install" in err and "pip install 'curve-risk[" in err, err


@pytest.mark.slow
def test_the_serve_install_says_which_extra_each_command_needs(serve_site: Path) -> None:
    """Every command's --help, and running those that need an extra, in a serve install: a
    help text, or one line naming the extra and how to install it; never a traceback. The
    client is in it: `curve replay` and `curve loadtest` run (here against no server)."""
    dead = "http://127.0.0.1:9"
    runs = [[name, "--help"] for name in COMMANDS] + [
        ["replay", "--preset", "source", "--url", dead],
        ["loadtest", "--sessions", "1", "--url", dead],
        ["train", "--out", "/nonexistent/x"],
        ["plot", "report.json", "--out", "/nonexistent"],
        ["bench", "training-probe", "--help"],
    ]
    results = {" ".join(r["argv"]): r for r in run_serve_install(serve_site, runs)}  # type: ignore[arg-type]
    for key in (f"replay --preset source --url {dead}", f"loadtest --sessions 1 --url {dead}"):
        ran = results.pop(key)  # ran: the generator's log lines, then the error
        assert "Traceback" not in str(ran["err"]) and ran["status"] == 2, ran
        assert str(ran["err"]).splitlines()[-1].endswith("start one (`make serve`) or pass --url")
    _check_help_or_one_line(results)
    _check_needs(
        results,
        {
            "train --help": "train",
            "plot report.json --out /nonexistent": "train",
            "bench training-probe --help": "train",
        },
    )
    # A command whose flags import nothing shows its help, and says what its run needs.
    text = " ".join(str(results["plot --help"]["out"]).split())  # as one line, unwrapped
    assert results["plot --help"]["status"] == 0, text
    assert "; needs the train and plot extras (" in text, text
    for name in ("sim", "serve", "openapi", "replay", "loadtest"):
        assert results[f"{name} --help"]["status"] == 0, results[f"{name} --help"]


@pytest.mark.slow
def test_without_the_client_extra_replay_and_loadtest_name_it(serve_only_site: Path) -> None:
    runs = [["replay", "--help"], ["loadtest", "--help"], ["replay", "--preset", "source"]]
    results = {" ".join(r["argv"]): r for r in run_serve_install(serve_only_site, runs)}  # type: ignore[arg-type]
    _check_help_or_one_line(results)
    _check_needs(results, {"loadtest --help": "client", "replay --preset source": "client"})
    text = " ".join(str(results["replay --help"]["out"]).split())
    assert results["replay --help"]["status"] == 0 and "; needs the client extra (" in text, text


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (
            ["train", "--out", "x", "--source", "1"],
            "--source 1 leaves the val and test split empty (the source is split 7/1/2): "
            "use --source 6 or more",
        ),
        (
            ["evaluate", "--out", "x", "--protocol", "paper", "--source", "4"],
            "--source 4 leaves the val split empty",
        ),
        (["train", "--out", "x", "--shifted", "0"], "--shifted must be 1 or more"),
        (["train", "--out", "x", "--epochs", "0"], "--epochs must be 1 or more"),
        (["sim", "--set", "colour=1"], "--set expects FIELD=VALUE with FIELD one of seed, "),
        (["sim", "--set", "seed=abc"], "--set seed=abc: seed takes a JSON int like 0"),
        (["replay", "--frames", "/nonexistent.json"], "cannot read /nonexistent.json"),
        (["replay", "--preset", "nowhere"], "unknown preset 'nowhere'"),
        (
            ["replay", "--url", "http://127.0.0.1:9", "--preset", "source"],
            "no server at http://127.0.0.1:9",
        ),
        (["loadtest", "--url", "http://127.0.0.1:9"], "no server at http://127.0.0.1:9"),
    ],
    ids=lambda v: " ".join(v) if isinstance(v, list) else "",
)
def test_a_mistake_is_one_line_naming_the_fix_and_status_2(
    argv: list[str], expected: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    (line,) = err.splitlines()
    assert line.startswith(f"curve {argv[0]}: error: ") and expected in line, line


def test_a_wrong_dota_clip_names_where_the_names_are(capsys: pytest.CaptureFixture[str]) -> None:
    from curve_lab.dota import default_directory

    assert main(["replay", "--dota", "no-such-clip"]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    if default_directory().is_dir():
        assert "no DoTA clip 'no-such-clip': the " in line and str(default_directory()) in line
    else:
        assert "set CURVE_DOTA_DIR" in line


def test_replay_reads_curve_sims_json_lines(tmp_path: Path) -> None:
    from curve_client.replay import file_frames

    out = tmp_path / "seqs.jsonl"
    assert main(["sim", "--set", "num_sequences=3", "--set", "seed=4", "--out", str(out)]) == 0
    lines = out.read_text().splitlines()
    assert len(lines) == 3
    frames, what = file_frames(out, 2)
    assert what.startswith(f"{out} #2 label=")
    assert [f.frame_index for f in frames] == [
        f["frame_index"] for f in json.loads(lines[2])["frames"]
    ]
    with pytest.raises(ValueError, match="has 3 sequences: --index 0 to 2, not 3"):
        file_frames(out, 3)
    (tmp_path / "bad.json").write_text("[{]")
    with pytest.raises(ValueError, match="neither JSON nor JSON lines"):
        file_frames(tmp_path / "bad.json")
    (tmp_path / "odd.json").write_text('[{"frame_index": 0}]')
    with pytest.raises(ValueError, match="frame 0 is not an API frame object"):
        file_frames(tmp_path / "odd.json")


def test_plot_without_anything_to_plot_is_an_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    report = json.loads((ROOT / "reports" / "windows" / "evaluation.json").read_text())
    report["noise"], report["adaptation"] = {}, {}
    path = tmp_path / "evaluation.json"
    path.write_text(json.dumps(report))
    assert main(["plot", str(path), "--out", str(tmp_path / "plots")]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert "nothing to plot" in line and "--checkpoint" in line
    assert not list((tmp_path / "plots").glob("*.png"))


@pytest.mark.parametrize("name", COMMANDS)
def test_every_default_is_shown_once(name: str) -> None:
    parser = build_parser([name], discover())
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    command = sub.choices[name]
    assert command.formatter_class is HelpFormatter
    formatter = command._get_formatter()
    for action in command._actions:
        shown = formatter._expand_help(action) if action.help else ""
        assert shown.count("(default") <= 1, (name, action.dest, shown)
        assert "(default: None)" not in shown, (name, action.dest)


@pytest.mark.parametrize("bench", ["model-latency", "generator-speed", "training-probe",
                                   "readout-probe"])  # fmt: skip
def test_bench_usage_names_the_command_typed(bench: str, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as done:
        main(["bench", bench, "--help"])
    assert done.value.code == 0
    assert capsys.readouterr().out.startswith(f"usage: curve bench {bench} ")


def test_train_and_evaluate_default_to_the_same_protocol() -> None:
    defaults = {}
    for name in ("train", "evaluate"):
        parser = build_parser([name], discover())
        args = parser.parse_args([name, "--out", "x"])
        defaults[name] = args.protocol
    assert defaults == {"train": "windows", "evaluate": "windows"}
