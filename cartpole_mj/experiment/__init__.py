"""Application: the thesis experiments as TOML configs (:mod:`.config`)."""
