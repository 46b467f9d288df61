"""Result writers: the JSON result document and the Excel report."""
