"""The application: the command line, reproduce, sweeps on Dask, figures, reports and the
tuning report. It sits on diagrams/, which sits on systems/, which sits on the robot
model and the math of bounded_force/ itself."""
