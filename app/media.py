"""Media types of the files the service reads and writes."""

XLSX_MEDIA_TYPE = "application/vnd.openxmlformats-officedocument.spreadsheetml.sheet"
"""A CO2MPAS input workbook, a result's report, an auditor's export."""
