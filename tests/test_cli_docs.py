"""The shell lines of README.md and docs/*.md against the command line they document.

Every ``chaincal`` invocation in a shell block (README's indented blocks, the docs' fenced
``sh``/``ini``/plain blocks, systemd ``ExecStart=`` lines) names an existing command and only
options its ``--help`` lists; README's synopses list every option of every command; the safe
blocks (accounts and tokens, backups, the set-up commands) run as written in a temporary HOME,
with ``/srv/`` moved under it. A command-line option added without its line in README.md fails
here with the option's name.
"""
import contextlib
import io
import os
import re
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

import pytest

from chaincal.cli import EXTERNAL_COMMANDS, main

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BUILTIN = {"run", "precision", "evaluate", "simulate", "export", "report"}
COMMANDS = BUILTIN | set(EXTERNAL_COMMANDS)
#: a chaincal invocation: at the start of a simple command (after env assignments, runuser,
#: exec, a pipe, ExecStart=), the program chaincal (any path to it), its sub-command
INVOCATION = re.compile(r"(?:^|[|;&]|\bdo\b|\bExecStart=|--\s|\bexec\s)\s*(?:[A-Z_]+=\S+\s+)*"
                        r"(?:[\w./-]*/)?chaincal\s+(--?[a-z-]+|[a-z][a-z-]*)")


def shell_blocks(path: Path) -> list[list[tuple[int, str]]]:
    """The shell-like blocks of a Markdown file: fenced (not json/python/nginx/ts) and, in
    README.md, indented ones; each a list of (line number, text)."""
    blocks, cur, fence = [], None, None
    lines = path.read_text().splitlines()
    for i, ln in enumerate(lines, 1):
        m = re.match(r"^```(\w*)", ln)
        if m and fence is None:
            fence = m.group(1) or "plain"
            cur = [] if fence in ("sh", "bash", "ini", "plain") else None
            continue
        if ln.startswith("```") and fence is not None:
            if cur is not None:
                blocks.append(cur)
            fence, cur = None, None
            continue
        if fence is not None:
            if cur is not None:
                cur.append((i, ln))
            continue
        if path.name == "README.md" and ln.startswith("    ") and ln.strip():
            if blocks and blocks[-1] and blocks[-1][-1][0] == i - 1 and getattr(blocks[-1], "indented", False):
                blocks[-1].append((i, ln.strip()))
            else:
                b = IndentedBlock([(i, ln.strip())])
                blocks.append(b)
    return blocks


class IndentedBlock(list):
    indented = True


def strip_comment(line: str) -> str:
    """The line without a trailing ``# comment`` (a # after blanks, outside quotes)."""
    out, quote = [], None
    for k, ch in enumerate(line):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (k == 0 or line[k - 1] in " \t"):
            break
        out.append(ch)
    return "".join(out).rstrip()


def invocations():
    """(file:line, sub-command, the text of its arguments) of every chaincal call in the docs."""
    found = []
    for path in DOCS:
        for block in shell_blocks(path):
            for i, raw in block:
                line = strip_comment(raw)
                if line.startswith("chaincal: "):  # an example of output, not a command
                    continue
                for m in INVOCATION.finditer(line):
                    rest = line[m.end():]
                    rest = re.split(r"\s\|\s*(?:[\w./-]*/)?chaincal\s|;|&&", rest)[0]
                    found.append((f"{path.relative_to(ROOT)}:{i}", m.group(1), rest))
    return found


@lru_cache(maxsize=None)
def help_options(command: str) -> frozenset[str]:
    """The long options ``chaincal COMMAND --help`` lists."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), pytest.raises(SystemExit):
        main([command, "--help"])
    return frozenset(re.findall(r"(?<![\w-])(--[a-z][a-z0-9-]*)", buf.getvalue()))


def test_docs_have_chaincal_lines():
    calls = invocations()
    assert len(calls) >= 50, len(calls)
    assert {c for _, c, _ in calls} >= {"run", "serve", "backup", "token", "board", "calibrate-camera", "init"}


def test_every_documented_command_and_option_exists():
    bad = []
    for where, cmd, rest in invocations():
        if cmd in ("--help", "--version"):
            continue
        if cmd not in COMMANDS:
            bad.append(f"{where}: no command chaincal {cmd}")
            continue
        for opt in re.findall(r"(?<![\w-])(--[a-z][a-z0-9-]*)", rest):
            if opt not in help_options(cmd):
                bad.append(f"{where}: chaincal {cmd} has no option {opt}")
    assert not bad, "\n".join(bad)


def test_readme_synopses_list_every_option():
    """README's command-line section names each command with all the options of its --help."""
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Command line", 1)[1].split("\n## ", 1)[0]
    synopses: dict[str, str] = {}
    for ln in section.splitlines():
        m = re.match(r"^    chaincal ([a-z-]+)\b(.*)$", ln)
        if m:
            synopses[m.group(1)] = synopses.get(m.group(1), "") + " " + strip_comment(m.group(2))
    missing = []
    for cmd in sorted(COMMANDS):
        if cmd not in synopses:
            missing.append(f"chaincal {cmd}: no synopsis line")
            continue
        for opt in sorted(help_options(cmd) - {"--help"}):
            if opt not in synopses[cmd]:
                missing.append(f"chaincal {cmd}: {opt} is not in its README synopsis")
    assert not missing, "\n".join(missing)


def test_service_downloads_table_lists_every_kind():
    from chaincal.service.routers.downloads import CAMERA_KINDS, KINDS

    text = (ROOT / "docs/service.md").read_text()
    table = text.split("| kind | file |", 1)[1].split("\n\n", 1)[0]
    listed = set(re.findall(r"`([a-z0-9-]+)(?:/<camera>)?`", table.split("\n", 2)[2]))
    assert set(KINDS) | set(CAMERA_KINDS) <= listed, sorted(set(KINDS) | set(CAMERA_KINDS) - listed)


def test_results_doc_names_the_summary_file_the_writers_write():
    text = (ROOT / "docs/results.md").read_text()
    row = next(ln for ln in text.splitlines() if ln.startswith("| `metrics_summary_csv("))
    assert "`<name>_summary.csv`" in row
    src = (ROOT / "backend/chaincal/exports.py").read_text()
    assert '_summary.csv"' in src.split("def all_exports", 1)[1]


SAFE = {"user", "token", "backup", "check", "export-all", "init", "board", "migrate"}


def test_safe_documented_blocks_run_as_written(tmp_path):
    """The account, token and maintenance blocks of service.md and security.md and the set-up
    blocks of docs/setup.md, line by line in a temporary HOME (/srv/ under it; a password asked
    on a terminal is piped instead)."""
    home = tmp_path / "home"
    (home / "work").mkdir(parents=True)
    bindir = home / "bin"
    env = {k: v for k, v in os.environ.items() if not k.startswith(("CHAINCAL_", "XDG_"))}
    p = subprocess.run(["bash", str(ROOT / "scripts/link.sh")], env={**env, "CHAINCAL_BIN_DIR": str(bindir),
                       "HOME": str(home)}, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    env.update(HOME=str(home), PATH=f"{bindir}:/usr/bin:/bin", PW="correct horse battery")
    ran = []
    for name in ("service.md", "security.md", "setup.md"):
        work = home / name  # the blocks of one file share a working folder, in order
        work.mkdir()
        srv = tmp_path / name / "srv"  # each file its own site
        for block in shell_blocks(ROOT / "docs" / name):
            script = []
            for i, raw in block:
                line = strip_comment(raw).replace("/srv/", f"{srv}/")
                m = INVOCATION.search(line)
                if line.startswith("export CHAINCAL_DATA_DIR="):
                    script.append(line)
                    continue
                if not m or m.group(1) not in SAFE:
                    continue
                if re.search(r"chaincal user (add|passwd)\b", line) and "--password-stdin" not in line:
                    line = 'echo "$PW" | ' + line + " --password-stdin"  # no terminal in a test
                if "calib/" in line or "cell3/session.json:P1" in line:
                    continue  # needs photographs of the user's own camera
                script.append(line)
                ran.append(f"{name}:{i}: {line}")
            if len(script) > 1 or (script and not script[0].startswith("export ")):
                p = subprocess.run(["bash", "-e", "-c", "\n".join(script)], cwd=work, env=env,
                                   capture_output=True, text=True, timeout=600)
                assert p.returncode == 0, (name, script, p.stdout, p.stderr)
                assert "Traceback" not in p.stderr
    assert any("token issue" in r for r in ran) and any("backup" in r for r in ran)
    assert any("chaincal init" in r for r in ran) and any("chaincal board" in r for r in ran)
    assert list((tmp_path / "service.md" / "srv" / "backups").glob("chaincal-*.db")), \
        "the documented backup folder was created"
