"""Generated pymavlink dialect modules (python -m mavlink_defs.generate); do not edit."""
