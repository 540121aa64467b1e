"""Generate ``fdid_v20.py`` from ``fdid.xml`` with pymavlink's mavgen (Python 3, MAVLink 2).

``python -m fdid.dialect.generate`` rewrites the committed module; ``--check`` only compares and
exits 1 when it is stale. The XMLs that ``fdid.xml`` includes are taken from the installed
pymavlink, so the generated code matches the pymavlink the project runs with.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import logging
import shutil
import sys
import tempfile
from pathlib import Path

from fdid.dialect import MODULE_PATH, XML_PATH
from fdid.errors import FdidError

log = logging.getLogger(__name__)

# ruff must neither lint nor reformat generated code; prepended to mavgen's output
HEADER = "# ruff: noqa\n# fmt: off\n"
INCLUDED_XMLS = ("common.xml", "standard.xml", "minimal.xml")


def pymavlink_xml_dir() -> Path:
    """The folder of the MAVLink 2 XML definitions shipped inside pymavlink."""
    from pymavlink import dialects

    return Path(dialects.__file__).parent / "v20"


def generate_source(xml_path: Path = XML_PATH) -> str:
    """The Python source mavgen makes from ``xml_path`` (with :data:`HEADER` prepended)."""
    from pymavlink.generator import mavgen

    with tempfile.TemporaryDirectory(prefix="fdid-mavgen-") as tmp:
        folder = Path(tmp)
        shutil.copy(xml_path, folder / xml_path.name)
        for name in INCLUDED_XMLS:
            shutil.copy(pymavlink_xml_dir() / name, folder / name)
        out = folder / "fdid_v20.py"
        opts = mavgen.Opts(str(out), wire_protocol="2.0", language="Python3", validate=True)
        chatter = io.StringIO()
        with contextlib.redirect_stdout(chatter), contextlib.redirect_stderr(chatter):
            ok = mavgen.mavgen(opts, [str(folder / xml_path.name)])
        if not ok or not out.is_file():
            raise FdidError(f"mavgen failed on {xml_path}:\n{chatter.getvalue()[-2000:]}")
        return HEADER + out.read_text()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m fdid.dialect.generate", description=__doc__)
    p.add_argument("--check", action="store_true", help="only compare; exit 1 when stale")
    args = p.parse_args(argv)
    source = generate_source()
    current = MODULE_PATH.read_text() if MODULE_PATH.is_file() else ""
    if args.check:
        if source != current:
            print(f"{MODULE_PATH} is stale: run python -m fdid.dialect.generate", file=sys.stderr)
            return 1
        return 0
    MODULE_PATH.write_text(source)
    print(f"wrote {MODULE_PATH}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
