"""dkmpc.experiments"""
