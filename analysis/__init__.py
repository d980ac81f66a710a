"""Model-based analysis of the primitives: reliability models, bounds, design, model checks."""
