"""TP-HSMM models: parameters, learning, duration tables and condition models (docs/theory.md §6, §7)."""
