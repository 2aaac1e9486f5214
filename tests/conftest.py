"""Test configuration: float64 on, as at every errorlab entry point."""

import errorlab

errorlab.enable_x64()
