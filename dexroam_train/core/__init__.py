"""The foundation: the 53-D state / 56-D action layout, SE(3) and rotation math, the action
space (encode / decode), dataset metadata, statistics and JSON helpers.

Imports nothing of the project (the import contract in pyproject.toml, `[tool.importlinter]`,
checks it): every other layer builds on these modules.
"""
