"""An error raised on the client side (fake): a request that timed out, a link that is gone."""


class KClientException(Exception):
    def __init__(self, error_code: int, error_sub_code: int = 0, message: str = "") -> None:
        self._code, self._sub = error_code, error_sub_code
        super().__init__(f"Client error name={error_code}, sub name={error_sub_code} => {message}")

    def get_error_code(self) -> int:
        return self._code

    def get_error_sub_code(self) -> int:
        return self._sub
