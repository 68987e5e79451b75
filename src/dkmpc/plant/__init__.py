"""dkmpc.plant"""
