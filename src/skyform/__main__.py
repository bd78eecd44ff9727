from skyform.cli.app import main

main()
