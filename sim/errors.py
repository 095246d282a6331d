"""The one error of a bad simulator setting."""

from __future__ import annotations


class SimSettingError(ValueError):
    """A simulator setting with a value it cannot take; the message starts with its name."""

    def __init__(self, setting: str, value: object, expected: str):
        self.setting = setting
        self.expected = expected
        super().__init__(f"{setting}: {value!r} is not allowed; expected {expected}")
