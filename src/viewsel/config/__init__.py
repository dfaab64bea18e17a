"""The run configuration: its schema (one pydantic model per stage section), loading with overrides, and the record of which keys a stage read."""
