"""qfwall.identify"""
