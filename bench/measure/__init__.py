"""`bench measure`: a measuring campaign on a PUS or RSS machine, files only (no identification)."""
