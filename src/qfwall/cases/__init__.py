"""qfwall.cases"""
