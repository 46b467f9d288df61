"""The evidence behind the model's checks and fitted constants, measured on the development sets.

* ``broken_inputs``: how often the calibration's quality checks fire on the shared cases as given (false
  alarms) and on the same cases broken on purpose (detection);
* ``constants``: every constant fitted on development data, with the data it was fitted on and its choice
  with one set left out.
"""
