"""The version of rehab_app (recorded in every run and shown by ``rehab-app --version``)."""

VERSION = "0.3.0"
