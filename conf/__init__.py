"""Hydra configuration groups (installed as dexroam_train.conf).

Hydra imports this package to read its YAML files, so the structured-config schemas those files
start from (`train_schema`, `adamw_schema`, ...; dexroam_train/training/config.py) are
in the ConfigStore whenever they are read: the apps, Hydra's compose API and the tests.
"""

from dexroam_train.training.config import register as _register

_register()
