"""Print the README's quick-start commands, one a line, as written (comments dropped).

.ci/run runs exactly these, in order; tests/test_install.py holds them to the README.
"""

import re
import sys
from pathlib import Path

text = (Path(__file__).resolve().parent.parent / "README.md").read_text(encoding="utf-8")
m = re.search(r"## Quick start\s+```bash\n(.*?)```", text, re.S)
if m is None:
    sys.exit("README.md has no '## Quick start' bash block")
for line in m.group(1).splitlines():
    cmd = line.split(" #", 1)[0].strip()
    if cmd:
        print(cmd)
