"""dkmpc.data"""
