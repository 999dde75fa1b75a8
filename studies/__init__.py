"""Study definitions (TOML) and the report builder."""
