"""lidarcap-synth: shared utilities and the command-line front end.

The stage packages (`motions`, `simulate`, `train`) depend only on the small
utility modules here (`config`, `atomic`); `cli` and `pipeline` sit on top of
every stage.
"""

__version__ = "0.1.0"
