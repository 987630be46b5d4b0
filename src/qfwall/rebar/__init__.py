"""qfwall.rebar"""
