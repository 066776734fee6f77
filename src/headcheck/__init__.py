"""headcheck: comparison tests of an INS heading channel against a reference channel.

The method is Granovskii, Kudryavtsev, Untilov, "Comparison tests of INS heading channel.
Reference channel with zero systematic error", Giroskopiya i Navigatsiya 25(3), 2017.
Formula numbers in comments, e.g. ``# (12')``, are the paper's.
"""

__version__ = "0.1.0"
