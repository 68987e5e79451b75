"""dkmpc.plots"""
