"""The paper's sufficient conditions, checked numerically: Theorem 1 (the observer) and
Theorem 3 (the closed loop with the dynamic rule), in the printed and the proof's reading
(`conditions.py`; docs/theorems.md derives each line)."""
