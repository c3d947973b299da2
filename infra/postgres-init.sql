CREATE DATABASE prefect OWNER stylepredict;
CREATE DATABASE mlflow_auth OWNER stylepredict;
