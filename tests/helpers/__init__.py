"""Helpers shared by several test modules, imported normally (``from tests.helpers.X import ...``).

pyproject.toml's ``[tool.pytest.ini_options] pythonpath`` puts the repository root on ``sys.path``.
"""
