"""Inputs are data, never code: YAML only through safe loaders, no code tags, no paths out of the data folder, no
network while loading, checking or piloting a protocol.

Grep-level (AST) checks over every Python file of the platform, and behavioural checks: ``!!python/...`` tags in
every YAML the platform reads are refused without running; protocol fields that become path components cannot
leave the study tree; ``socket`` is made to fail while protocols are loaded/checked and a short pilot runs.
"""

from __future__ import annotations

import ast
import re
import socket
from pathlib import Path

import pytest
import yaml

from experiment.cli import main
from experiment.errors import UserError
from experiment.protocol.loader import load_protocol, parse_protocol
from tests.paths import ROOT as REPO

CODE = sorted(
    p
    for top in ("experiment", "analysis", "tests", "scripts", "tools")
    if (REPO / top).is_dir()
    for p in (REPO / top).rglob("*.py")
)
PLATFORM = [p for p in CODE if p.relative_to(REPO).parts[0] != "tests"]
SAFE_LOADERS = {"SafeLoader", "CSafeLoader", "BaseLoader", "CBaseLoader"}
YAML_LOADS = {"load", "load_all", "unsafe_load", "unsafe_load_all", "full_load", "full_load_all", "compose", "parse"}
EXP1 = (REPO / "protocols" / "exp1_pilot.yaml").read_text(encoding="utf-8")
EXP2 = (REPO / "protocols" / "exp2.yaml").read_text(encoding="utf-8")


def _calls(path: Path) -> list[tuple[ast.Call, str]]:
    """(call node, dotted name of the callee) of every call in ``path``."""

    def name(node: ast.AST) -> str:
        if isinstance(node, ast.Name):
            return node.id
        if isinstance(node, ast.Attribute):
            return f"{name(node.value)}.{node.attr}"
        return "?"

    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    return [(n, name(n.func)) for n in ast.walk(tree) if isinstance(n, ast.Call)]


def test_the_scan_sees_the_code() -> None:
    assert len(PLATFORM) > 40 and any(p.name == "loader.py" for p in PLATFORM)
    assert sum(name == "yaml.safe_load" for p in PLATFORM for _, name in _calls(p)) >= 5


@pytest.mark.parametrize("path", CODE, ids=[str(p.relative_to(REPO)) for p in CODE])
def test_yaml_is_loaded_only_with_safe_loaders(path: Path) -> None:
    """No yaml.load/unsafe_load/full_load, and yaml.compose/parse only with an explicit safe Loader."""
    for call, name in _calls(path):
        if not name.startswith("yaml.") or name.split(".")[-1] not in YAML_LOADS:
            continue
        loader = next((k.value for k in call.keywords if k.arg == "Loader"), None)
        if loader is None and len(call.args) > 1:
            loader = call.args[1]
        loader_name = getattr(loader, "attr", getattr(loader, "id", None))
        assert loader_name in SAFE_LOADERS, f"{path}:{call.lineno}: {name}(...) without a safe Loader"
    text = path.read_text(encoding="utf-8")
    assert not re.search(r"\b(Unsafe|Full)Loader\b|yaml\.Loader\b|\bCLoader\b", text.replace("yaml.Loader=", "")), path


@pytest.mark.parametrize("path", PLATFORM, ids=[str(p.relative_to(REPO)) for p in PLATFORM])
def test_no_code_from_data(path: Path) -> None:
    """No eval/exec/compile, pickle/marshal/shelve loads, os.system or shell=True anywhere in the platform."""
    banned = {"eval", "exec", "compile", "pickle.load", "pickle.loads", "marshal.load", "marshal.loads", "os.system"}
    banned |= {"os.popen", "shelve.open", "dill.load", "dill.loads", "__import__", "importlib.import_module"}
    # fixed tables of module names (CLI commands, bench names, device backends), never text from an input file
    # (exports.py: the lazy export tables written in the package __init__ files; parallel.py: the units' modules a
    # local cluster preloads before forking its workers, a constant tuple of the caller, e.g. cmd_pilot.UNIT_MODULES)
    fixed = ("cli.py", "bench/cmd_bench.py", "devices/__init__.py", "exports.py", "parallel.py")
    allowed_import = {REPO / "experiment" / f for f in fixed}
    # the CAN codec runs the source it generates from the DBC, which holds integers and names of its own only
    # (test_generated_codec_source_holds_no_text_of_the_dbc below)
    allowed_exec = {REPO / "experiment" / "devices" / "can_config.py"}
    for call, name in _calls(path):
        if name == "exec" and path in allowed_exec:
            continue
        if name in ("importlib.import_module", "__import__"):
            literal = bool(call.args) and isinstance(call.args[0], ast.Constant)
            if literal or path in allowed_import:
                continue
        if name == "compile" or name.endswith(".compile"):
            continue  # re.compile and friends; builtin compile would show up as exec/eval use anyway
        assert name not in banned, f"{path}:{call.lineno}: {name}() must not run on input data"
        for k in call.keywords:
            if k.arg == "shell" and isinstance(k.value, ast.Constant) and k.value.value is True:
                raise AssertionError(f"{path}:{call.lineno}: subprocess with shell=True")


def test_cli_imports_only_its_fixed_table() -> None:
    from experiment import cli

    text = (REPO / "experiment" / "cli.py").read_text(encoding="utf-8")
    assert "importlib.import_module(module_name)" in text and "module_name, help_text = COMMANDS[name]" in text
    assert all(m.startswith(("experiment.", "analysis.")) for m, _ in cli.COMMANDS.values())


# -- code tags are refused, never run ------------------------------------------------------------------------------
TAGS = [
    "!!python/object/apply:os.system ['touch {pwned}']",
    "!!python/object/apply:subprocess.call [['touch', '{pwned}']]",
    "!!python/object/new:os.system ['touch {pwned}']",
    "!!python/name:os.system",
    "!!python/module:os",
    "!!python/object:builtins.object {{}}",
]


@pytest.mark.parametrize("tag", TAGS)
@pytest.mark.parametrize(
    "where",
    ["seed", "title", "  mpc", "  backend", "simulated_participant", "constraints"],  # nested: "  key"
)
def test_python_tags_in_a_protocol_are_refused(tag: str, where: str, tmp_path: Path) -> None:
    pwned = tmp_path / "PWNED"
    key = where
    value = tag.format(pwned=pwned)
    text = re.sub(rf"^{key}:.*$", f"{key}: {value}", EXP2, count=1, flags=re.M)
    if text == EXP2:
        text = EXP2 + f"\n{key}: {value}\n"
    assert value in text
    p = tmp_path / "p.yaml"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(UserError, match=r"invalid YAML: could not determine a constructor for the tag"):
        load_protocol(p)
    assert not pwned.exists()


def _run_refused(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    return err


def test_python_tags_in_every_other_yaml_input(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Constraints file, simulate scenario, identify rule file, scripted answers: the tag is an error."""
    monkeypatch.chdir(tmp_path)
    pwned = tmp_path / "PWNED"
    tag = TAGS[0].format(pwned=pwned)
    cons = tmp_path / "cons.yaml"
    cons.write_text(f"format: {tag}\nforce_N: 12.5\n", encoding="utf-8")
    proto = tmp_path / "p.yaml"
    proto.write_text(re.sub(r"^constraints:.*$", "constraints_file: cons.yaml", EXP2, flags=re.M), encoding="utf-8")
    assert "cons.yaml" in _run_refused(["check", str(proto)], capsys)
    scen = tmp_path / "s.yaml"
    scen.write_text(f"name: {tag}\nduration_s: 1\nreference: {{to: 1}}\n", encoding="utf-8")
    assert "s.yaml:1: invalid YAML" in _run_refused(["simulate", str(scen), "--out", "out"], capsys)
    rule = tmp_path / "rule.yaml"
    rule.write_text(f"max_rating: {tag}\n", encoding="utf-8")
    assert "rule.yaml" in _run_refused(["identify", "data", "--out", "c.json", "--rule", str(rule)], capsys)
    answers = tmp_path / "answers.yaml"
    answers.write_text(f"format: {tag}\n", encoding="utf-8")
    real = tmp_path / "real.yaml"
    real.write_text(EXP2, encoding="utf-8")
    argv = ["run", str(real), "--participant", "P01", "--answers", str(answers), "--data", "data", "--no-display"]
    assert "answers.yaml" in _run_refused(argv, capsys)
    assert not pwned.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["cons.yaml", "p.yaml", "s.yaml", "rule.yaml",
                                                                 "answers.yaml", "real.yaml"])  # fmt: skip


def test_alias_bomb_is_not_expanded(tmp_path: Path) -> None:
    """A "billion laughs" document in a free-form field (controller is a mapping of anything) is refused or
    loaded without expanding 10^9 nodes (safe_load shares aliased nodes; this must return in seconds)."""
    bomb = "controller:\n  a0: &a0 [x, x, x, x, x, x, x, x, x, x]\n"
    for i in range(1, 9):
        bomb += f"  a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]\n"
    text = re.sub(r"^controller:\n(  .*\n)+", bomb, EXP2, flags=re.M)
    assert "*a7" in text
    with pytest.raises(UserError):
        parse_protocol(text, tmp_path / "bomb.yaml")


# -- paths: no protocol field reaches outside the study tree --------------------------------------------------
ESCAPES = ["../x", "../../etc", "/tmp/x", "a/b", "..", ".", "x\x00", "sub-P01/../../x", "~root"]


@pytest.mark.parametrize("value", ESCAPES)
@pytest.mark.parametrize("field", ["experiment", "condition", "questionnaire"])
def test_path_fields_cannot_escape(field: str, value: str, tmp_path: Path) -> None:
    doc = yaml.safe_load(EXP2)
    if field == "experiment":
        doc["experiment"] = value
    elif field == "condition":
        doc["conditions"][0]["id"] = value
        doc.get("order", {}).pop("sequence", None)
    else:
        doc["procedure"]["questionnaires"] = [value, *doc["procedure"]["questionnaires"]]
    with pytest.raises(UserError, match=r"experiment|conditions\[0\]\.id|questionnaires"):
        parse_protocol(yaml.safe_dump(doc), tmp_path / "p.yaml")


def test_storage_refuses_names_and_symlinks_out_of_the_tree(tmp_path: Path) -> None:
    from experiment.storage.session import StudyTree

    tree = StudyTree(tmp_path / "data", pilot=True)
    for bad in ("../x", "a/b", "..", "x\x00"):
        with pytest.raises(UserError):
            tree.session_dir("P01", bad)
    outside = tmp_path / "outside"
    outside.mkdir()
    (tree.root / "sourcedata").mkdir()
    (tree.root / "sourcedata" / "sub-P02").symlink_to(outside)
    with pytest.raises(UserError, match="resolves outside the study tree"):
        tree.session_dir("P02", "exp1")


# -- no network while loading, checking or piloting ------------------------------------------------------------
class NetworkUsed(AssertionError):
    pass


@pytest.fixture
def no_network(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Every way to open a socket raises (and is logged); python-can's Bus too."""
    used: list[str] = []

    def refuse(what: str):
        def f(*args: object, **kwargs: object) -> None:
            used.append(what)
            raise NetworkUsed(f"{what} opened while handling input")

        return f

    class NoSocket(socket.socket):
        def __init__(self, *args: object, **kwargs: object) -> None:
            refuse("socket.socket")()

    monkeypatch.setattr(socket, "socket", NoSocket)
    for name in ("create_connection", "create_server", "socketpair", "fromfd", "getaddrinfo"):
        monkeypatch.setattr(socket, name, refuse(f"socket.{name}"))
    try:
        import can

        monkeypatch.setattr(can, "Bus", refuse("can.Bus"))
        monkeypatch.setattr(can.interface, "Bus", refuse("can.interface.Bus"))
    except ImportError:
        pass
    return used


def test_loading_and_checking_protocols_opens_no_socket(no_network: list[str], capsys) -> None:  # noqa: ANN001
    corpus = sorted((REPO / "tests" / "bad_inputs").glob("*.yaml"))
    good = sorted((REPO / "protocols").glob("*.yaml"))
    can_variant = re.sub(r"^  backend: sim", "  backend: can", EXP2, flags=re.M)
    assert "backend: can" in can_variant
    for p in good + corpus:
        try:
            load_protocol(p)
        except UserError:
            pass
    parse_protocol(can_variant, REPO / "protocols" / "can.yaml")
    for p in good:
        assert main(["check", str(p)]) == 0
        assert main(["check", str(p), "--participant", "P03"]) == 0
    assert no_network == []


@pytest.mark.slow
def test_short_pilot_writes_only_inside_its_tree_and_opens_no_socket(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, no_network: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    """A real (shortened) Exp 1 pilot, in-process: every file created is inside --data, and no socket opens."""
    proto = tmp_path / "proto" / "short.yaml"
    proto.parent.mkdir()
    short = re.sub(r"directions: \[[^]]*\]", 'directions: ["+x", "-x"]', EXP1)  # two pulses
    short = re.sub(r"first_onset_s: [\d.]+", "first_onset_s: 1.5", short)
    short = re.sub(r"settle_s: [\d.]+", "settle_s: 0.5", short)
    assert 'directions: ["+x", "-x"]' in short
    proto.write_text(short, encoding="utf-8")
    wd = tmp_path / "wd"
    wd.mkdir()
    monkeypatch.chdir(wd)
    before = {p for p in tmp_path.rglob("*")}
    rc = main(["pilot", str(proto), "--participants", "1", "--seed", "3", "--data", str(tmp_path / "tree")])
    assert rc == 0, capsys.readouterr().err
    created = {p for p in tmp_path.rglob("*")} - before
    assert created and all(p.is_relative_to(tmp_path / "tree") for p in created), sorted(map(str, created))
    assert (tmp_path / "tree" / "sourcedata" / "sub-P01" / "ses-exp1" / "session.json").is_file()
    assert no_network == []


def test_generated_codec_source_holds_no_text_of_the_dbc() -> None:
    """The compiled CAN codec's source is integers, its own names and two fixed strings: no signal or message name,
    no scale or limit of the DBC (they are bound by index in its namespace), so no DBC file can become code."""
    from experiment.devices import can_config as cc

    own = {"def", "crc", "word", "decode", "data", "values", "c", "T", "w", "v", "r", "q", "raw", "round", "divmod",
           "len", "int", "from_bytes", "range_error", "bad_frame", "return", "if", "not", "or", "else", "raise",
           "True", "False", "also", "taken", "for", "NaN", "xFF", "little", "Crc"}  # fmt: skip
    codec = cc.FrameCodec()
    for m in codec.compiled.values():
        src = m.source
        strings = re.findall(r"'[^']*'|\"[^\"]*\"", src)
        assert set(strings) <= {"'little'", "'Crc'"}, (m.name, strings)
        for word in re.findall(r"[A-Za-z_][A-Za-z_0-9]*", src):
            assert word in own or re.fullmatch(r"(N|S|O|LO|HI|DLO|DHI|v)\d+", word), (m.name, word)
        assert m.name not in src and not any(g.name in src for g in m.checked if g.name not in own)
