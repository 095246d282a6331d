repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.14.1
    hooks:
      - id: ruff-check
      - id: ruff-format
  - repo: local
    hooks:
      # the import contract of pyproject.toml (layers, a foundation that imports nothing of the
      # project, no cycles), on the installed layout
      - id: import-contract
        name: import contract (lint-imports)
        entry: bash .ci/lint-imports
        language: system
        pass_filenames: false
        types: [python]
