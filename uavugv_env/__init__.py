"""placeholder during install"""
