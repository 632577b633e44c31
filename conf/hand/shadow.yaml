name: shadow
