"""Command line, training and evaluation for netcapture (top of the import chain:
train -> agents -> netcapture_env -> physics)."""
