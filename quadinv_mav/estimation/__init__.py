"""Online estimators of the flown vehicle (pure: no I/O, no clock; the caller passes dt)."""
