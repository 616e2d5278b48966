"""Files: atomic writes, text files with one-line errors, the geometry JSON, the plan CSV, field
checks."""
