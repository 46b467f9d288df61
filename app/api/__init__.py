"""HTTP routes, one module per resource; each route translates HTTP into a service call and back."""
