"""The docs, the ``.msg`` comments and the package configuration agree with the code
(issue 12 item 8).

- docs/interfaces.md's "Parameter reference (generated)" is exactly what the command written
  there (``python -m quad_common.ros_params --markdown ...``) prints now;
- ``ControllerStatus.mode``: the .msg comment and docs/interfaces.md name every value of
  ``quad_control.core.safety.MODE_NAMES`` as ``<value> <name>``;
- no .msg comment lists law names (``bstc | bsmc | pid``: the registry has more);
- the loop QoS in docs/deployment.md and docs/interfaces.md is ``quad_common.qos``'s;
- each ament_python package's setup.cfg (what ``colcon test`` runs) has pytest.ini's markers
  and warning filters, and every test file it lists exists.
"""

from __future__ import annotations

import configparser
import contextlib
import io
import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
MSG = ROOT / "src" / "quad_interfaces" / "msg"
PYTHON_PACKAGES = ("quad_common", "quad_sim", "quad_control")
GENERATED = "## Parameter reference (generated)"


def _generated_part(text: str) -> tuple[list[str], str]:
    """(modules of the regenerate command, the tables after it) of docs/interfaces.md."""
    section = text[text.index(GENERATED) :]
    end = section.find("\n## ", len(GENERATED))
    section = section if end < 0 else section[: end + 1]
    command = re.search(r"`(python -m quad_common\.ros_params --markdown [^`]+)`", section)
    assert command, "docs/interfaces.md: no regenerate command in the generated reference"
    modules = shlex.split(command.group(1))[4:]
    tables = section[section.index("\n### ") + 1 :]
    return modules, tables


def test_generated_parameter_reference_is_current() -> None:
    from quad_common.ros_params import main

    modules, tables = _generated_part((DOCS / "interfaces.md").read_text(encoding="utf-8"))
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["--markdown", *modules]) == 0
    want = out.getvalue()
    assert tables.strip() == want.strip(), (
        "docs/interfaces.md's generated parameter reference is stale: regenerate it with the "
        "command written above it"
    )


def _comment(msg_file: str, field: str) -> str:
    for line in (MSG / msg_file).read_text(encoding="utf-8").splitlines():
        code, _, comment = line.partition("#")
        if code.split()[1:2] == [field]:
            return comment
    raise AssertionError(f"{msg_file}: no field {field}")


def test_controller_status_mode_values_agree() -> None:
    from quad_control.core.safety import MODE_NAMES

    msg = _comment("ControllerStatus.msg", "mode")
    text = (DOCS / "interfaces.md").read_text(encoding="utf-8")
    doc = text[text.index("- `ControllerStatus`") :]
    doc = doc[: doc.index("\n- ")]
    for value, name in enumerate(MODE_NAMES):
        assert f"{value} {name}" in msg, f"ControllerStatus.msg mode: {value} {name}"
        assert f"{value} {name}" in doc, (
            f"docs/interfaces.md ControllerStatus mode: {value} {name}"
        )
    assert f"{len(MODE_NAMES)} " not in msg, "ControllerStatus.msg mode: a value too many"


def test_no_msg_comment_lists_law_names() -> None:
    from quad_control.core.controllers import law_names

    names = "|".join(law_names())
    listing = re.compile(rf"\b({names})\s*[|,/]\s*({names})\b")
    found = [
        f"{f.name}: {line.strip()}"
        for f in sorted(MSG.glob("*.msg"))
        for line in f.read_text(encoding="utf-8").splitlines()
        if listing.search(line.partition("#")[2])
    ]
    assert not found, "law lists in .msg comments (say 'a law of the registry'): " + "; ".join(
        found
    )


def test_loop_qos_in_the_docs_is_the_code_s() -> None:
    from quad_common.qos import CLOCK_QOS, LOOP_DEPTH, LOOP_QOS, describe

    deployment = (DOCS / "deployment.md").read_text(encoding="utf-8")
    depths = {int(d) for d in re.findall(r"KEEP_LAST\((\d+)\)", deployment)}
    assert depths == {LOOP_DEPTH}, f"docs/deployment.md KEEP_LAST depths {depths}"
    interfaces = (DOCS / "interfaces.md").read_text(encoding="utf-8")
    for name, profile in (("LOOP_QOS", LOOP_QOS), ("CLOCK_QOS", CLOCK_QOS)):
        row = re.search(rf"^\| `{name}` \|[^|]*\| ([^|(]+\([^)]*\))", interfaces, re.M)
        assert row and row.group(1).strip() == describe(profile), (name, row and row.group(1))


def _pytest_section(path: Path, section: str) -> configparser.SectionProxy:
    parser = configparser.ConfigParser(interpolation=None)
    parser.read(path, encoding="utf-8")
    return parser[section]


@pytest.mark.parametrize("package", PYTHON_PACKAGES)
def test_colcon_test_config_matches_pytest_ini(package: str) -> None:
    ini = _pytest_section(ROOT / "pytest.ini", "pytest")
    cfg_path = ROOT / "src" / package / "setup.cfg"
    cfg = _pytest_section(cfg_path, "tool:pytest")
    for key in ("markers", "filterwarnings"):
        assert cfg[key].split() == ini[key].split(), f"{cfg_path.name} [{key}] != pytest.ini's"
    files = cfg["testpaths"].split()
    missing = [f for f in files if not (cfg_path.parent / f).is_file()]
    assert files and not missing, f"{package}/setup.cfg testpaths missing: {missing}"
    options = _pytest_section(cfg_path, "options")
    assert "pytest" in options["tests_require"].split(), "colcon test would not use pytest"
