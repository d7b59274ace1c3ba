"""lidarcap-synth, top floor: the `lidarcap` command, the pipeline, the studies, reports and export.

It composes the stages (`motions`, `simulate`, `realdata`, `train`), which share only the
ground package `common`; no stage imports this package (docs/architecture.md).
"""

__version__ = "0.1.0"
