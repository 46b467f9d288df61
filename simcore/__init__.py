"""simcore: a backward-looking longitudinal vehicle model for the WLTP to NEDC CO2 correlation.

Pure numpy/scipy/scikit-learn. No web, no database, no file formats beyond the package's own
regulatory data tables (cycles, fuels).
"""

MODEL_VERSION = "simcore-0.4.16"
