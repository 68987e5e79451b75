"""dkmpc.control"""
