"""Rewrite pyproject.toml's [tool.setuptools] packages list from the package folders (run after adding one).

Every folder below a top-level folder is listed: code packages (with ``__init__.py``) and data folders
(``model/``, ``scenes/``: importable as namespace packages, so setuptools warns unless they are listed; their
files are shipped by ``[tool.setuptools.package-data]``).
"""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TOP = {"protocol": "stairgrasp.protocol", "services": "stairgrasp.services", "adapters": "stairgrasp.adapters",
       "clients": "stairgrasp.clients"}
names = []
for folder, dotted in TOP.items():
    dirs = [ROOT / folder, *(d for d in (ROOT / folder).rglob("*") if d.is_dir())]
    for d in sorted(dirs):
        rel = d.relative_to(ROOT / folder)
        if any(part == "__pycache__" or part.startswith(".") or part.endswith(".egg-info") for part in rel.parts):
            continue
        if not any(f.is_file() for f in d.iterdir()):
            continue
        names.append(".".join([dotted, *rel.parts]) if rel.parts else dotted)
text = (ROOT / "pyproject.toml").read_text()
block = "packages = [\n" + "".join(f'    "{n}",\n' for n in names) + "]"
text = re.sub(r"packages = \[\n.*?\n\]", block, text, count=1, flags=re.S)
(ROOT / "pyproject.toml").write_text(text)
print("\n".join(names))
