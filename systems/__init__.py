"""Drake side of Grab-Strut: the PUMA 560 model, controller LeafSystems, planner and station."""
