"""Application: system identification from recordings (excitation, open-loop replay, fit)."""
