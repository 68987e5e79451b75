"""dkmpc.sim"""
