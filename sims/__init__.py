"""Environments only (OpenLock, bottles, scout game); they never import models/ or inference/."""
