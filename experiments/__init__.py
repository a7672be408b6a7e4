"""Study scripts (run them as `python experiments/NAME.py`); importable so that their tests import them."""
