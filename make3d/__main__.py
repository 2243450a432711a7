from make3d.cli.main import main

main()
