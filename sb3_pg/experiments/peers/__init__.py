"""Other libraries' algorithms run through the same benchmark (Tianshou's TRPO, NPG, REINFORCE)."""
