"""TP-HSMM models: parameters, learning, duration tables and condition models (math.md §6, §7)."""
