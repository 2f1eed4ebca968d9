//! Geodesy: one metric CRS for map and GNSS coordinates (PROJ).
