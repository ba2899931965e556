"""The README's "From Python" example runs as printed."""

import contextlib
import io
import re

from conftest import ROOT


def test_the_readme_example_runs(tmp_path, monkeypatch):
    text = (ROOT / "README.md").read_text()
    section = text.split("## From Python", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    assert len(code.strip().splitlines()) <= 12
    # Run where the example's relative paths lead to the project's models.
    (tmp_path / "spudd_models").symlink_to(ROOT / "spudd_models")
    monkeypatch.chdir(tmp_path)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "README.md", "exec"), {})
    printed = out.getvalue()
    assert "listen" in printed and "[0.85 0.15]" in printed and "mean_discounted" in printed
    assert (tmp_path / "tiger.policy").is_file()
