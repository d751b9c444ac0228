"""Pieces shared by the sb3-pg algorithms: parameter groups, schedules, buffers and maths."""
