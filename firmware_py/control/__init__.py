"""firmware_py/control."""
