from aerobridge.cli import main

main()
