"""qfwall.lattice"""
