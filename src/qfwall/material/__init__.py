"""qfwall.material"""
