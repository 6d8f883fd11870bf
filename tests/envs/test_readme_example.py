"""The README's ten-line example runs as written."""

from pathlib import Path


def test_readme_example_runs():
    text = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    block = text.split("## Ten lines", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    assert len(block.strip().splitlines()) <= 14
    scope: dict = {}
    exec(compile(block, "README.md", "exec"), scope)
    obs, info = scope["obs"], scope["info"]
    assert obs["pose"].shape == (3,)
    assert "position_error_m" in info and "nees" in info
