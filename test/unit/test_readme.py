"""The README's example controller test is the file the suite runs, line for line."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_readme_example_is_the_example_test():
    readme = ROOT.joinpath("README.md").read_text()
    example = ROOT.joinpath("test", "integration", "test_example_controller.py").read_text()
    start = readme.index("```python\n# test/test_controller.py")
    block = readme[start:readme.index("```\n", start + 3)].splitlines()[2:]  # after the fence and the path line
    body = example[example.index("import pytest"):].splitlines()
    assert block == body
