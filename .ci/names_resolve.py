"""Read pyright's JSON report (stdin) and fail if any ``cvtgym`` import or module attribute is
unresolved: static tools must find every name of the package in the checkout itself
(``pyproject.toml``: ``[tool.pyright] extraPaths``). Other pyright findings are reported as a count
only (the project's type checker in CI is mypy)."""

import json
import re
import sys

report = json.load(sys.stdin)
unresolved = [d for d in report["generalDiagnostics"]
              if (d.get("rule") == "reportMissingImports" and re.search(r'"cvtgym[."]', d["message"]))
              or (d.get("rule") == "reportAttributeAccessIssue" and re.search(r'of module "cvtgym', d["message"]))]
for d in unresolved:
    print(f"{d['file']}:{d['range']['start']['line'] + 1}: {d['message'].splitlines()[0]}")
s = report["summary"]
print(f"pyright: {s['filesAnalyzed']} files, every cvtgym name resolved: {'no' if unresolved else 'yes'} "
      f"({s['errorCount']} other findings, not gated)")
sys.exit(1 if unresolved else 0)
