"""The base of every config section: unknown keys are errors, every field carries a description."""

from __future__ import annotations

from typing import Any, ClassVar

from pydantic import BaseModel, ConfigDict, model_serializer


class Section(BaseModel):
    # every number of a config is finite: NaN or infinity is refused where it is read, naming its key
    model_config = ConfigDict(extra="forbid", use_attribute_docstrings=True, validate_default=True,
                              allow_inf_nan=False)

    LATER_KEYS: ClassVar[dict[str, Any]] = {}
    """Keys added after the formats were fixed, each with the value a run made before it existed had: a dump
    (run_config.yaml, every manifest's config, the Makefile chain's stamps) holds such a key only when it leaves
    that value, so the files that hold a config keep their bytes where its meaning is unchanged."""

    @model_serializer(mode="wrap")
    def _omit_later_keys_at_their_old_value(self, handler):
        data = handler(self)
        for key, old in self.LATER_KEYS.items():
            if isinstance(data, dict) and getattr(self, key) == old:
                data.pop(key, None)
        return data
