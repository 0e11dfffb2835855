"""The paper's sufficient conditions, checked numerically, in the printed and the proof's
reading (docs/theorems.md derives each line): ``checks.py`` a checked line and the certificate
of a reading, ``theorem1.py`` the observer's condition (3.8), ``theorem3.py`` the closed loop
with the dynamic rule (3.22)-(3.23) and the matrix of (3.27), ``conditions.py`` every line of a
scenario, on one graph or on each graph of a schedule."""
