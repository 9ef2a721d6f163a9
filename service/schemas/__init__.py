"""Request and response models, one module per resource (SPEC §4 field names)."""
