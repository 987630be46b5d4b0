"""qfwall.fem"""
