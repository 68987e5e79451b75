"""dkmpc.koopman"""
