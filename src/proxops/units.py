"""Unit constants. Everything inside proxops is SI; these convert at the edges."""

IN_M = 0.0254
"""One inch in metres (exact). The paper's numbers are round inches."""

CM_M = 0.01
"""One centimetre in metres."""

UNIT_M = {"m": 1.0, "cm": CM_M, "in": IN_M}
"""Length unit name -> metres, for user-facing options such as ``--units``."""
